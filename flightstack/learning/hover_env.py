"""The hover / position-hold training task on the batched simulator: N vehicles, each told to hold a
position setpoint, flown by a ``position..mixer`` policy (four motor commands, Hwangbo et al. 2017).

* **Timing**: the policy acts at ``policy_rate_hz`` (100 Hz, the runtime's rate); each action is held for
  ``substeps`` physics steps of ``physics_dt_s`` (2.5 ms, the SITL's step): 4 per action.
* **Observation**: the runtime's builder (``position_v1``, raw: the policy card carries the normalisation)
  computed from :meth:`BatchedQuad.estimate` — never truth — with the previous motor command appended,
  so the network sees in training what :class:`~flightstack.policy.neural_controller.NeuralController`
  feeds it in flight. The critic gets the same builder on ground truth (asymmetric actor-critic:
  the value function may use what the policy must not).
* **Action**: ``a ∈ [-1, 1]⁴`` (clipped) → motor command ``u = offset + scale · a`` (0 … 1 of top
  speed), ``offset`` the hover command and ``scale = 1 − offset``, so ``a = 0`` hovers the nominal
  vehicle and ``a = 1`` is full speed; the scale and offset go into the policy card.
* **Resets**: the setpoint ``pos_offset_m`` (per axis) from the vehicle, a random heading and a setpoint
  heading up to ``yaw_offset_rad`` from it. A ``throw_fraction`` of the episodes start as a throw (roll
  and pitch up to ±``throw_tilt_rad``, velocity and body rate up to ±``throw_speed_mps`` /
  ±``throw_rate_radps`` per axis, the issue's throw test), the others near hover.
* **Disturbances** (off by default): a steady wind per episode of up to ``wind_max_mps`` from a random
  horizontal direction, and in a ``moving_fraction`` of the episodes a setpoint moving at a constant
  horizontal velocity of up to ``sp_speed_max_mps`` with that velocity as its feed-forward (what a
  GUIDED leg or a mission gives the position span).
* **Reward** (per policy step, on ground truth): ``exp(−cost)`` with ``cost = w_pos |e_p| + w_vel |e_v| +
  w_rate |ω| + w_tilt (1 − cos tilt) + w_yaw |ψ_err| + w_smooth |Δu|₁`` (position error drives it, the
  rest damps), minus ``crash_penalty`` on the step that terminates. Every step flown earns something in
  (0, 1], so surviving always pays; ``|e_p|`` (not its square) keeps a pull towards the setpoint down to
  millimetres.
* **Ends**: terminated when the vehicle leaves the ``box_m`` box around the setpoint (per axis), goes
  below the ground (down > 0) or its state is not finite; truncated after ``episode_s``. Ended
  vehicles are reset in the same step (the returned observation is the new episode's first; the last
  one of the ended episode is returned beside it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import torch

from flightstack.learning.batched_quad import BatchedQuad, quat_to_matrix
from flightstack.learning.obs_torch import position_v1
from flightstack.learning.quad_model import QuadModel
from flightstack.learning.randomisation import Randomisation
from flightstack.policy.policy_file import make_card

BUILDER = "position_v1"
SPAN = "position..mixer"
OUTPUT = "motors"
ACTION_SIZE = 4
OBS_SIZE = 22


@dataclass(frozen=True)
class HoverTaskConfig:
    num_envs: int = 256
    policy_rate_hz: float = 100.0
    physics_dt_s: float = 0.0025
    episode_s: float = 5.0
    setpoint_down_m: float = -10.0          # NED down of the setpoints (10 m above the ground)
    pos_offset_m: float = 1.5               # vehicle start within ± this of the setpoint, per axis
    yaw_offset_rad: float = math.pi         # setpoint heading within ± this of the vehicle's
    throw_fraction: float = 0.5
    throw_tilt_rad: float = math.pi / 2
    throw_speed_mps: float = 2.0
    throw_rate_radps: float = 2.0
    calm_tilt_rad: float = 0.2
    calm_speed_mps: float = 0.5
    calm_rate_radps: float = 0.5
    box_m: float = 4.0
    wind_max_mps: float = 0.0
    moving_fraction: float = 0.0
    sp_speed_max_mps: float = 0.0
    crash_penalty: float = 10.0
    w_pos: float = 1.0
    w_vel: float = 0.1
    w_rate: float = 0.05
    w_tilt: float = 0.5
    w_yaw: float = 0.2
    w_smooth: float = 0.5

    @property
    def substeps(self) -> int:
        n = round(1.0 / (self.policy_rate_hz * self.physics_dt_s))
        if n < 1 or abs(n * self.policy_rate_hz * self.physics_dt_s - 1.0) > 1e-9:
            raise ValueError(f"policy period 1/{self.policy_rate_hz} Hz is not a whole number of "
                             f"{self.physics_dt_s} s physics steps")
        return n

    @property
    def max_episode_steps(self) -> int:
        return round(self.episode_s * self.policy_rate_hz)

    @classmethod
    def from_dict(cls, d: dict) -> "HoverTaskConfig":
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"unknown [env] keys {sorted(unknown)}")
        return cls(**d)


def randomisation_from_dict(d: dict | None) -> Randomisation:
    """A :class:`Randomisation` from a config table; ``{"none": true}`` is the nominal vehicle."""
    d = dict(d or {})
    if d.pop("none", False):
        return Randomisation.none()
    if "latency_steps" in d:
        d["latency_steps"] = tuple(int(v) for v in d["latency_steps"])
    return Randomisation(**d)


def quat_from_euler(roll_rad: torch.Tensor, pitch_rad: torch.Tensor, yaw_rad: torch.Tensor) -> torch.Tensor:
    """Batched Z-Y-X Euler angles → scalar-last quaternions (:func:`flightstack.frames.quat_from_euler`)."""
    cr, sr = torch.cos(roll_rad / 2), torch.sin(roll_rad / 2)
    cp, sp = torch.cos(pitch_rad / 2), torch.sin(pitch_rad / 2)
    cy, sy = torch.cos(yaw_rad / 2), torch.sin(yaw_rad / 2)
    return torch.stack((sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                        cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy), dim=-1)


class HoverEnv:
    """The batched task (torch, CPU, float32). ``step(action) → (obs, reward, terminated, truncated, info)``
    with ``obs = {"policy": [N, 22] from the estimate, "critic": [N, 22] from truth}``."""

    def __init__(self, cfg: HoverTaskConfig, model: QuadModel, randomisation: Randomisation | None = None,
                 seed: int = 0):
        self.cfg = cfg
        self.model = model
        self.randomisation = randomisation if randomisation is not None else Randomisation()
        self.num_envs = cfg.num_envs
        self.substeps = cfg.substeps
        self.max_episode_steps = cfg.max_episode_steps
        hover = model.hover_command
        self.action_offset = torch.full((ACTION_SIZE,), hover)
        self.action_scale = torch.full((ACTION_SIZE,), 1.0 - hover)
        self.seed(seed)

    # ------------------------------------------------------------------ state
    def seed(self, seed: int, stagger: bool = False) -> None:
        """Start afresh from ``seed``: a new simulator and random stream, every vehicle reset.
        ``stagger``: start each episode's clock at a random step, so that time limits (and resets) spread
        over the episode length instead of all vehicles ending together."""
        n = self.num_envs
        self.quad = BatchedQuad(self.model, n, dt_s=self.cfg.physics_dt_s, randomisation=self.randomisation,
                                seed=2 * seed + 1)
        self.generator = torch.Generator().manual_seed(2 * seed)
        self.sp_pos_ned_m = torch.zeros(n, 3)
        self.sp_yaw_rad = torch.zeros(n)
        self.sp_vel_ff_ned_mps = torch.zeros(n, 3)
        self.prev_action = torch.zeros(n, ACTION_SIZE)
        self.episode_length_buf = torch.zeros(n, dtype=torch.long)
        self.episode_return = torch.zeros(n)
        self.throw = torch.zeros(n, dtype=torch.bool)
        self.reset_envs(torch.arange(n))
        if stagger:
            self.episode_length_buf = torch.randint(0, self.max_episode_steps, (n,), generator=self.generator)
        self.obs = self.observe()

    def reset_envs(self, env_ids: torch.Tensor) -> None:
        """Draw new episodes for ``env_ids``: setpoint, start state (calm or thrown), vehicle figures."""
        c, k = self.cfg, len(env_ids)
        if k == 0:
            return
        # One draw for the episode's 19 uniform figures (columns below), each mapped to its range.
        u = torch.rand(k, 19, generator=self.generator)
        sym = 2.0 * u - 1.0                                       # uniform in [-1, 1]
        throw = u[:, 0] < c.throw_fraction
        moving = u[:, 1] < c.moving_fraction
        tilt = torch.where(throw, c.throw_tilt_rad, c.calm_tilt_rad)
        spread = torch.stack((torch.where(throw, c.throw_speed_mps, c.calm_speed_mps),
                              torch.where(throw, c.throw_rate_radps, c.calm_rate_radps)), dim=1)
        roll, pitch = (sym[:, 2:4] * tilt[:, None]).unbind(1)
        yaw = sym[:, 4] * math.pi
        sp_pos = torch.zeros(k, 3)
        sp_pos[:, 2] = c.setpoint_down_m
        pos = sp_pos + sym[:, 5:8] * c.pos_offset_m
        vel, omega = (sym[:, 8:14].view(k, 2, 3) * spread[:, :, None]).unbind(1)
        self.sp_pos_ned_m[env_ids] = sp_pos
        self.sp_yaw_rad[env_ids] = torch.remainder(yaw + sym[:, 14] * c.yaw_offset_rad + math.pi,
                                                   2 * math.pi) - math.pi
        sp_vel = torch.zeros(k, 3)
        sp_vel[:, :2] = sym[:, 15:17] * (c.sp_speed_max_mps * moving[:, None])
        self.sp_vel_ff_ned_mps[env_ids] = sp_vel
        wind_dir, wind_speed = sym[:, 17] * math.pi, u[:, 18] * c.wind_max_mps
        self.quad.wind_ned_mps[env_ids] = torch.stack(
            (wind_speed * torch.cos(wind_dir), wind_speed * torch.sin(wind_dir), torch.zeros(k)), dim=1)
        self.prev_action[env_ids] = self.action_offset
        self.episode_length_buf[env_ids] = 0
        self.episode_return[env_ids] = 0.0
        self.throw[env_ids] = throw
        self.quad.reset(env_ids, pos, vel, quat_from_euler(roll, pitch, yaw), omega)

    # ------------------------------------------------------------------ observation
    def _build(self, state: dict[str, torch.Tensor], rows: torch.Tensor | None = None) -> torch.Tensor:
        task = (self.sp_pos_ned_m, self.sp_yaw_rad, self.sp_vel_ff_ned_mps, self.prev_action)
        if rows is not None:
            state = {k: v[rows] for k, v in state.items()}
            task = tuple(v[rows] for v in task)
        return position_v1(state["pos_ned_m"], state["vel_ned_mps"], state["quat"], state["rate_frd_radps"], *task)

    def truth(self) -> dict[str, torch.Tensor]:
        q = self.quad
        return {"pos_ned_m": q.pos_ned_m, "vel_ned_mps": q.vel_ned_mps, "quat": q.quat,
                "rate_frd_radps": q.rate_frd_radps}

    def observe(self, rows: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Fresh observation tensors (the policy's from the estimate, the critic's from truth), of every
        vehicle or of ``rows``."""
        return {"policy": self._build(self.quad.estimate(), rows), "critic": self._build(self.truth(), rows)}

    def policy_card(self, name: str, obs_mean: list[float], obs_std: list[float], hidden: list[int],
                    activation: str, provenance: dict) -> dict:
        """The card of a tanh-output MLP trained on this task: its span, builder, rate and action scaling."""
        return make_card(name, SPAN, OUTPUT, builder=BUILDER, rate_hz=self.cfg.policy_rate_hz, obs_mean=obs_mean,
                         obs_std=obs_std, scale=self.action_scale.tolist(), offset=self.action_offset.tolist(),
                         hidden=hidden, activation=activation, output_activation="tanh", provenance=provenance)

    def motor_command(self, action: torch.Tensor) -> torch.Tensor:
        """Normalised action ``[-1, 1]`` → motor command 0 … 1 (clipped)."""
        return self.action_offset + self.action_scale * action.clamp(-1.0, 1.0)

    # ------------------------------------------------------------------ step
    def step(self, action: torch.Tensor):
        """One policy step for every vehicle: hold the command for ``substeps`` physics steps, score it,
        end and reset the episodes that are over. Returns ``(obs, reward, terminated, truncated, info)``;
        ``info["final_obs"]`` holds the ended episodes' last observation (rows of the ended vehicles),
        ``info["episode_return"]`` / ``info["episode_length"]`` their totals."""
        c = self.cfg
        u = self.motor_command(action)
        for _ in range(self.substeps):
            self.quad.step(u)
        self.sp_pos_ned_m += self.sp_vel_ff_ned_mps / c.policy_rate_hz
        truth = self.truth()
        err = self.sp_pos_ned_m - truth["pos_ned_m"]
        dcm = quat_to_matrix(truth["quat"])
        cos_tilt = dcm[:, 2, 2]
        heading_err = torch.remainder(torch.atan2(dcm[:, 1, 0], dcm[:, 0, 0]) - self.sp_yaw_rad + math.pi,
                                      2 * math.pi) - math.pi
        cost = (c.w_pos * err.norm(dim=1) + c.w_vel * (truth["vel_ned_mps"] - self.sp_vel_ff_ned_mps).norm(dim=1)
                + c.w_rate * truth["rate_frd_radps"].norm(dim=1) + c.w_tilt * (1.0 - cos_tilt)
                + c.w_yaw * heading_err.abs() + c.w_smooth * (u - self.prev_action).abs().sum(dim=1))
        reward = torch.exp(-cost)
        self.prev_action = u
        finite = torch.stack([torch.isfinite(v).all(dim=1) for v in truth.values()]).all(dim=0)
        terminated = ((err.abs() > c.box_m).any(dim=1) | (truth["pos_ned_m"][:, 2] > 0.0) | ~finite
                      | ~torch.isfinite(reward))
        reward = torch.where(torch.isfinite(reward), reward, 0.0) - c.crash_penalty * terminated.float()
        self.episode_length_buf += 1
        self.episode_return += reward
        truncated = (self.episode_length_buf >= self.max_episode_steps) & ~terminated
        done = terminated | truncated
        obs = self.observe()
        info: dict = {}
        ended = done.nonzero().squeeze(1)
        if len(ended):
            info["final_obs"] = {k: v[ended].clone() for k, v in obs.items()}
            info["ended"] = ended
            info["episode_return"] = self.episode_return[ended].clone()
            info["episode_length"] = self.episode_length_buf[ended].clone()
            self.reset_envs(ended)
            fresh = self.observe(ended)                    # the new episodes' first observations
            for k in obs:
                obs[k][ended] = fresh[k]
        self.obs = obs
        return obs, reward, terminated, truncated, info
