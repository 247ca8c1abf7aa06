"""How well a policy flies the hover task: one deterministic episode per vehicle of a seeded
:class:`~flightstack.learning.hover_env.HoverEnv`, scored the way the issue's SITL suite scores flights.

* ``mean_return``: the task's return per episode (up to the episode's first end);
* ``survival``: share of episodes that ran to the time limit (never left the box, hit the ground or
  went non-finite);
* ``pos_rms_truth_m`` / ``pos_rms_estimate_m``: RMS of the position error (truth, and the estimate the
  policy sees) over the episode after ``settle_s``, pooled over the surviving calm starts;
* ``throws_recovered``: share of thrown starts level within 15°, under 0.5 m/s and 0.5 rad/s at
  ``recover_s`` (3 s) and still flying — the issue's throw test, in this simulator.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import torch

from flightstack.learning.batched_quad import quat_to_matrix
from flightstack.learning.hover_env import HoverEnv, HoverTaskConfig

#: the issue's recovery test
LEVEL_RAD = math.radians(15.0)
SPEED_MPS = 0.5
RATE_RADPS = 0.5


@dataclass(frozen=True)
class HoverScore:
    episodes: int
    mean_return: float
    survival: float
    pos_rms_truth_m: float
    pos_rms_estimate_m: float
    throws: int
    throws_recovered: float

    def as_dict(self) -> dict:
        return asdict(self)


@torch.inference_mode()
def evaluate_hover(env: HoverEnv, act: Callable[[torch.Tensor], torch.Tensor], seed: int, settle_s: float = 3.0,
                   recover_s: float = 3.0) -> HoverScore:
    """Fly one episode on every vehicle of ``env`` (reseeded with ``seed``); ``act`` maps the policy
    observation ``[N, 22]`` to normalised actions ``[N, 4]`` in [-1, 1]."""
    env.seed(seed)
    n, steps, rate = env.num_envs, env.max_episode_steps, env.cfg.policy_rate_hz
    settle, recover = round(settle_s * rate), round(recover_s * rate)
    if not settle < steps or not recover <= steps:
        raise ValueError(f"episode of {env.cfg.episode_s} s is too short for settle_s / recover_s")
    throw = env.throw.clone()
    flying = torch.ones(n, dtype=torch.bool)
    ret = torch.zeros(n)
    sq_truth, sq_est, count = torch.zeros(n), torch.zeros(n), 0
    recovered = torch.zeros(n, dtype=torch.bool)
    obs = env.obs
    for k in range(1, steps + 1):
        obs, reward, terminated, truncated, _ = env.step(act(obs["policy"]))
        ended = terminated | truncated
        ret += torch.where(flying, reward, 0.0)
        flying &= ~terminated
        if k > settle and k < steps:          # at the time limit the returned state is a new episode's
            sq_truth += (env.sp_pos_ned_m - env.quad.pos_ned_m).square().sum(dim=1)
            sq_est += obs["policy"][:, 9:12].square().sum(dim=1)
            count += 1
        if k == recover:
            q = env.quad
            tilt = torch.arccos(quat_to_matrix(q.quat)[:, 2, 2].clamp(-1.0, 1.0))
            recovered = (flying & ~ended & (tilt < LEVEL_RAD) & (q.vel_ned_mps.norm(dim=1) < SPEED_MPS)
                         & (q.rate_frd_radps.norm(dim=1) < RATE_RADPS))
    calm = flying & ~throw
    pooled = max(int(calm.sum()) * count, 1)
    return HoverScore(
        episodes=n, mean_return=float(ret.mean()), survival=float(flying.float().mean()),
        pos_rms_truth_m=math.sqrt(float(sq_truth[calm].sum()) / pooled),
        pos_rms_estimate_m=math.sqrt(float(sq_est[calm].sum()) / pooled),
        throws=int(throw.sum()), throws_recovered=float((recovered & throw).sum()) / max(int(throw.sum()), 1))


def evaluate_config(config: dict, model, randomisation, act: Callable[[torch.Tensor], torch.Tensor],
                    seed: int) -> dict:
    """``act`` flown once per vehicle of a training config's seeded evaluation task: its ``[env]`` task in
    still air with fixed setpoints, unless the ``[eval]`` table says otherwise (the score every trainer
    reports before and after training)."""
    e = config.get("eval", {})
    cfg = HoverTaskConfig.from_dict({**config.get("env", {}), "num_envs": int(e.get("num_envs", 256)),
                                     "episode_s": float(e.get("episode_s", 5.0)),
                                     "wind_max_mps": float(e.get("wind_max_mps", 0.0)),
                                     "moving_fraction": float(e.get("moving_fraction", 0.0))})
    env = HoverEnv(cfg, model, randomisation, seed=0)
    with torch.no_grad():
        score = evaluate_hover(env, act, seed=10_000 + seed, settle_s=float(e.get("settle_s", 3.0)),
                               recover_s=float(e.get("recover_s", 3.0)))
    return score.as_dict()
