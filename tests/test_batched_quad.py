"""The batched torch simulator against real MuJoCo (sitl.quad_mujoco), and its randomisation, latency and
estimator-noise model."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from flightstack.actuator_command import ActuatorCommand
from flightstack.frames import quat_from_euler, quat_identity, quat_to_dcm
from flightstack.frames import quat_multiply as frames_multiply
from flightstack.learning.batched_quad import BatchedQuad, quat_multiply, quat_to_matrix
from flightstack.learning.randomisation import Randomisation
from sitl.quad_mujoco import QuadMujoco

torch.set_num_threads(1)

# Agreement over 1 s, open loop (MuJoCo float64, BatchedQuad float32). Measured: ~1e-5 m, ~1e-5 m/s,
# ~1e-4 °, ~2e-6 rad/s; leaving out the rolling moment and fuselage drag gives 0.2 m and 24° on the throw.
POS_TOL_M = 1e-3
VEL_TOL_MPS = 1e-3
ATT_TOL_DEG = 0.01
RATE_TOL_RADPS = 1e-3
STEPS = 400                                      # 1 s at the MJCF's 2.5 ms

#: (position NED, velocity NED, quaternion, body rate): hovering 5 m up, and just after a throw high up
STARTS = {
    "hover": ((0.0, 0.0, -5.0), (0.0, 0.0, 0.0), tuple(quat_identity()), (0.0, 0.0, 0.0)),
    "throw": ((0.0, 0.0, -30.0), (2.0, -1.0, 0.5), tuple(quat_from_euler(1.2, -0.6, 0.4)), (2.0, -1.5, 1.0)),
}


@pytest.fixture(scope="module")
def mujoco_quad() -> QuadMujoco:
    return QuadMujoco()


def _commands(hover: float) -> np.ndarray:
    """[STEPS, 4]: hover plus a sinusoid per motor, each its own frequency and phase, so that thrust,
    roll, pitch and yaw are all excited."""
    t_s = np.arange(STEPS) * 0.0025
    freq_hz, phase = np.array([1.3, 2.1, 2.9, 3.7]), np.array([0.0, 1.0, 2.0, 3.0])
    return hover + 0.03 * np.sin(2 * np.pi * freq_hz * t_s[:, None] + phase)


def _batched(quad: QuadMujoco, num_envs: int, randomisation: Randomisation, seed: int = 0) -> BatchedQuad:
    p = quad.params
    return BatchedQuad(p.quad_model(), num_envs, dt_s=p.physics_dt_s, randomisation=randomisation, seed=seed)


def _angle_deg(q1: np.ndarray, q2: np.ndarray) -> float:
    """Rotation angle between two scalar-last quaternions (asin form: exact near zero)."""
    v = q1[3] * q2[:3] - q2[3] * q1[:3] - np.cross(q1[:3], q2[:3])
    return math.degrees(2 * math.asin(min(1.0, float(np.linalg.norm(v)))))


def test_same_commands_give_the_mujoco_trajectory_over_one_second(mujoco_quad):
    """Both starts in one batch of two (rows must not interfere), each against its own MuJoCo run."""
    p = mujoco_quad.params
    cmd = _commands(p.hover_command)
    sim = _batched(mujoco_quad, 2, Randomisation.none())
    starts = [np.array(s, dtype=np.float64) for s in zip(*STARTS.values())]   # 4 arrays of [2, k]
    sim.reset(torch.arange(2), *(torch.tensor(s, dtype=torch.float32) for s in starts))
    rotor0 = sim.rotor_speed_radps.double().numpy().copy()
    worst = np.zeros((2, 4))
    traj_mj = []
    for env in range(2):
        mujoco_quad.set_state(*(s[env] for s in starts), rotor0[env])
        rows = []
        for k in range(STEPS):
            mujoco_quad.step(ActuatorCommand(0, True, cmd[k]), np.zeros(3))
            rows.append(mujoco_quad.truth())
        traj_mj.append(rows)
    for k in range(STEPS):
        sim.step(torch.tensor(np.repeat(cmd[k][None], 2, axis=0), dtype=torch.float32))
        for env in range(2):
            t = traj_mj[env][k]
            err = (np.abs(t.pos_ned_m - sim.pos_ned_m[env].numpy()).max(),
                   np.abs(t.vel_ned_mps - sim.vel_ned_mps[env].numpy()).max(),
                   _angle_deg(t.quat, sim.quat[env].double().numpy()),
                   np.abs(t.rate_frd_radps - sim.rate_frd_radps[env].numpy()).max())
            worst[env] = np.maximum(worst[env], err)
    # It moved: the sinusoids turned and carried it, so agreement is not two vehicles standing still.
    assert np.abs(traj_mj[0][-1].rate_frd_radps).max() > 0.5 and np.abs(traj_mj[0][-1].pos_ned_m[:2]).max() > 0.3
    for env, name in enumerate(STARTS):
        pos, vel, att, rate = worst[env]
        assert pos <= POS_TOL_M and vel <= VEL_TOL_MPS and att <= ATT_TOL_DEG and rate <= RATE_TOL_RADPS, \
            f"{name}: worst pos {pos:.2e} m, vel {vel:.2e} m/s, attitude {att:.2e}°, rate {rate:.2e} rad/s"
    np.testing.assert_allclose(sim.specific_force_frd_mps2[0].numpy(), traj_mj[0][-1].specific_force_frd_mps2,
                               atol=1e-3)


def _run(sim: BatchedQuad, steps: int, seed: int) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(steps):
        sim.step(0.5 + 0.1 * torch.rand((sim.num_envs, 4), generator=g))
        out.append(torch.cat([*sim.estimate().values(), sim.pos_ned_m, sim.quat], dim=-1))
    return out


def test_a_seed_gives_the_same_vehicles_and_the_same_flight(mujoco_quad):
    def flight(seed: int) -> tuple[torch.Tensor, torch.Tensor]:
        sim = _batched(mujoco_quad, 8, Randomisation(), seed=seed)
        sim.reset(torch.tensor([1, 5]), torch.zeros(3), torch.ones(3), torch.tensor([0.0, 0.0, 0.0, 1.0]),
                  torch.zeros(3))
        return torch.stack([sim.mass_kg, sim.thrust_coeff, sim.latency_steps.float()]), torch.stack(_run(sim, 50, 3))
    fig_a, traj_a = flight(11)
    fig_b, traj_b = flight(11)
    fig_c, traj_c = flight(12)
    assert torch.equal(fig_a, fig_b) and torch.equal(traj_a, traj_b)
    assert not torch.equal(fig_a, fig_c) and not torch.equal(traj_a, traj_c)


def test_randomised_figures_stay_within_their_bounds_and_fill_them(mujoco_quad):
    r = Randomisation(latency_steps=(1, 2))
    n = 4000
    sim = _batched(mujoco_quad, n, r, seed=5)
    qm = mujoco_quad.params.quad_model()
    figures = {
        "mass": (sim.mass_kg, qm.mass_kg, r.mass_frac),
        "inertia": (sim.inertia_kgm2, torch.tensor(qm.inertia_kgm2), r.inertia_frac),
        "thrust": (sim.thrust_coeff, qm.thrust_coeff, r.thrust_coeff_frac),
        "moment": (sim.moment_coeff_m, qm.moment_coeff_m, r.moment_coeff_frac),
        "tau_up": (sim.motor_tau_up_s, qm.motor_tau_up_s, r.motor_tau_frac),
        "tau_down": (sim.motor_tau_down_s, qm.motor_tau_down_s, r.motor_tau_frac),
        "drag": (sim.rotor_drag_coeff, qm.rotor_drag_coeff, r.rotor_drag_frac),
    }
    for name, (value, nominal, frac) in figures.items():
        scale = (value / nominal).reshape(n, -1)
        assert frac > 0 and scale.min() >= 1 - frac - 1e-6 and scale.max() <= 1 + frac + 1e-6, name
        assert scale.min() < 1 - 0.95 * frac and scale.max() > 1 + 0.95 * frac, name       # it does vary
        assert abs(float(scale.mean()) - 1.0) < 0.02 * frac + 0.01, name
    assert set(sim.latency_steps.tolist()) == {1, 2}
    before = sim.mass_kg.clone()
    sim.reset(torch.tensor([0]), torch.zeros(3), torch.zeros(3), torch.tensor([0.0, 0.0, 0.0, 1.0]), torch.zeros(3))
    assert before[0] != sim.mass_kg[0] and torch.equal(before[1:], sim.mass_kg[1:])   # only that one redrawn
    exact = _batched(mujoco_quad, 3, Randomisation.none())
    assert torch.allclose(exact.mass_kg, torch.tensor(qm.mass_kg)) and not exact.latency_steps.any()


def test_latency_delays_the_rotor_response_by_each_vehicles_steps(mujoco_quad):
    """A command step reaches the rotors exactly `latency_steps` physics steps later, per vehicle."""
    sim = _batched(mujoco_quad, 64, replace(Randomisation.none(), latency_steps=(0, 2)), seed=2)
    lat = sim.latency_steps.clone()
    assert set(lat.tolist()) == {0, 1, 2}
    hover = sim.rotor_speed_radps.clone()
    speeds = []
    for k in range(8):
        sim.step(torch.full((64, 4), 0.8 if k >= 2 else float(hover[0, 0] / sim.max_rotor_speed_radps)))
        speeds.append(sim.rotor_speed_radps[:, 0].clone())
    speeds = torch.stack(speeds)                                  # [step, env]
    first_rise = (speeds > hover[0, 0] + 1.0).float().argmax(dim=0)
    assert torch.equal(first_rise, 2 + lat)
    for d in (1, 2):                                              # the same response, shifted
        assert torch.equal(speeds[d:, lat == d][:, 0], speeds[:-d, lat == 0][:, 0])


def test_estimate_error_has_the_stated_size_and_truth_without_noise(mujoco_quad):
    r = replace(Randomisation.none(), pos_sigma_m=0.08, pos_down_sigma_m=0.2, att_sigma_rad=0.005,
                rate_sigma_radps=0.003)
    sim = _batched(mujoco_quad, 4000, r, seed=4)
    hover = torch.full((4000, 4), mujoco_quad.params.hover_command)
    for _ in range(40):
        sim.step(hover)
    est = sim.estimate()
    again = sim.estimate()
    assert all(torch.equal(est[k], again[k]) for k in est)          # no step, no new noise
    pos_std = (est["pos_ned_m"] - sim.pos_ned_m).std(dim=0)
    np.testing.assert_allclose(pos_std.numpy(), [0.08, 0.08, 0.2], rtol=0.08)
    rate_std = (est["rate_frd_radps"] - sim.rate_frd_radps).std(dim=0)
    np.testing.assert_allclose(rate_std.numpy(), 0.003, rtol=0.08)
    cos_half = (est["quat"] * sim.quat).sum(-1).abs().clamp(max=1.0)
    att_rms = float((2 * torch.acos(cos_half.double())).pow(2).mean().sqrt())
    assert 0.8 * 0.005 * math.sqrt(3) < att_rms < 1.2 * 0.005 * math.sqrt(3)   # three axes of 0.005 rad
    vel = est["vel_ned_mps"] - sim.vel_ned_mps
    assert torch.equal(vel, torch.zeros_like(vel))                 # a zero sigma adds nothing
    # Correlated, not white: one step later the position error has barely moved.
    sim.step(hover)
    moved = (sim.estimate()["pos_ned_m"] - sim.pos_ned_m) - (est["pos_ned_m"] - sim.pos_ned_m)
    assert float(moved.std()) < 0.1 * float(pos_std.mean())
    exact = _batched(mujoco_quad, 4, Randomisation.none())
    exact.step(torch.full((4, 4), 0.6))
    assert all(torch.equal(v, getattr(exact, k)) for k, v in exact.estimate().items())


def test_batched_quaternion_helpers_match_flightstack_frames():
    rng = np.random.default_rng(3)
    a, b = (q / np.linalg.norm(q, axis=1, keepdims=True) for q in rng.standard_normal((2, 5, 4)))
    ta, tb = torch.tensor(a), torch.tensor(b)
    np.testing.assert_allclose(quat_to_matrix(ta).numpy(), [quat_to_dcm(q) for q in a], atol=1e-12)
    np.testing.assert_allclose(quat_multiply(ta, tb).numpy(), [frames_multiply(x, y) for x, y in zip(a, b)],
                               atol=1e-12)


def test_each_vehicle_flies_its_own_drawn_figures(mujoco_quad):
    """A randomised vehicle moves exactly like an unrandomised one built from the figures it drew: every
    drawn figure reaches the dynamics, also after a reset of some vehicles only."""
    qm = mujoco_quad.params.quad_model()
    physics_only = replace(Randomisation().without_estimate_noise(), latency_steps=(0, 0))
    sim = _batched(mujoco_quad, 4, physics_only, seed=9)
    start = [torch.tensor(v, dtype=torch.float32) for v in STARTS["throw"]]
    sim.reset(torch.tensor([1, 3]), *start)                  # 1 and 3 redrawn; 0 and 2 keep their first draw
    sim.reset(torch.tensor([0, 2]), *start, rotor_speed_radps=sim.rotor_speed_radps[[1, 3]])
    cmd = torch.tensor(_commands(qm.hover_command), dtype=torch.float32)
    twins = []
    for i in range(4):
        figures = replace(qm, mass_kg=float(sim.mass_kg[i]), inertia_kgm2=tuple(sim.inertia_kgm2[i].tolist()),
                          thrust_coeff=float(sim.thrust_coeff[i]), moment_coeff_m=float(sim.moment_coeff_m[i]),
                          motor_tau_up_s=float(sim.motor_tau_up_s[i]), motor_tau_down_s=float(sim.motor_tau_down_s[i]),
                          rotor_drag_coeff=float(sim.rotor_drag_coeff[i]))
        twin = BatchedQuad(figures, 1, randomisation=Randomisation.none())
        twin.reset(torch.tensor([0]), *start, rotor_speed_radps=sim.rotor_speed_radps[i])
        twins.append(twin)
    for k in range(200):
        sim.step(cmd[k].expand(4, 4))
        for twin in twins:
            twin.step(cmd[k][None])
    for i, twin in enumerate(twins):
        for name in ("pos_ned_m", "vel_ned_mps", "quat", "rate_frd_radps", "rotor_speed_radps"):
            torch.testing.assert_close(getattr(sim, name)[i], getattr(twin, name)[0], rtol=1e-5, atol=1e-5,
                                       msg=lambda m, i=i, name=name: f"vehicle {i} {name}: {m}")
    assert float(sim.pos_ned_m[:, 2].std()) > 0.003         # and the draws made the vehicles differ
