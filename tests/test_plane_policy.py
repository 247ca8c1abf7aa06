"""The plane attitude policy (span ``attitude..surfaces``): relabelling from plane logs, a reduced
behaviour-cloning run that must learn, the shipped policy flying the 10° roll step in the full SITL
(JSBSim, sensors, the filter) within 10 % of PID's tracking error, the fallback to PID, and clear errors
for a missing or corrupt plane policy file."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flightstack.frames import quat_to_euler
from flightstack.learning.bc import flight_from_log
from flightstack.learning.plane_bc import fit_plane_bc, plane_demos
from flightstack.params import ParamError
from flightstack.policy.policy_file import PolicyFileError, load_policy
from sitl.frontend import DEFAULT_POLICIES
from sitl.plane_attitude import attitude_step, fly_excitation, make_plane_sim
from sitl.simulation import SimConfig, Simulation

SHIPPED = DEFAULT_POLICIES["plane"]
ROOT = Path(__file__).resolve().parent.parent
STEP_BAR = 1.10                 # policy RMS error ≤ 110 % of PID's on the same seed


@pytest.fixture(scope="module")
def pid_flight(tmp_path_factory):
    """A short PID excitation flight, logged (climb-out, then 20 s of random FBWA segments)."""
    return flight_from_log(fly_excitation(tmp_path_factory.mktemp("plane") / "log", seed=3, seconds=20.0))


def test_relabelling_reproduces_the_logged_surfaces(pid_flight):
    demos = plane_demos(pid_flight)
    assert len(demos.obs) > 2000 and np.isfinite(demos.obs).all()
    np.testing.assert_allclose(demos.actions, demos.logged, atol=1e-9)


def test_reduced_training_run_learns(pid_flight, tmp_path):
    config = {"hidden": [32, 32], "epochs": 12, "batch_size": 128, "lr": 3e-3}
    fit = fit_plane_bc(config, tmp_path, seed=0, flights=[pid_flight], progress=False)
    print(f"val loss {fit.initial_val_loss:.3f} -> {fit.val_loss:.4f}, surface RMS {np.round(fit.val_rms, 4)}, "
          f"{fit.seconds:.1f} s")
    assert fit.val_loss < 0.2 * fit.initial_val_loss            # learning happened: loss down by 5× or more
    assert max(fit.val_rms) < 0.1                              # surfaces within 0.1 of the PID's (±1 throw)
    policy = load_policy(fit.path, vehicle="plane", span="attitude..surfaces")
    assert policy.card["provenance"]["samples"] == fit.samples


def test_shipped_policy_flies_the_10_degree_roll_step_within_the_bar():
    pid = attitude_step(seed=1, axis="roll")
    nn = attitude_step(seed=1, axis="roll", policy_path=SHIPPED)
    print(f"10 deg roll step RMS error: PID {pid.rms_error_deg:.3f} deg, policy {nn.rms_error_deg:.3f} deg "
          f"({nn.rms_error_deg / pid.rms_error_deg:.3f} x), rise {pid.rise_s:.3f} / {nn.rise_s:.3f} s")
    assert nn.neural_fraction == 1.0                           # the policy flew every step of it
    assert nn.rms_error_deg <= STEP_BAR * pid.rms_error_deg
    assert nn.rise_s < 1.0 and abs(nn.overshoot) < 0.2


class _FailsAfter:
    """The shipped policy's network, its output NaN after ``calls_ok`` calls (100 Hz from the load)."""

    def __init__(self, net, calls_ok: int):
        self.net, self.calls_ok, self.calls = net, calls_ok, 0

    def __call__(self, obs):
        self.calls += 1
        return self.net(obs) if self.calls <= self.calls_ok else np.full(3, math.nan)


def test_non_finite_policy_output_falls_back_to_pid_in_the_same_step():
    policy = load_policy(SHIPPED, vehicle="plane")
    policy.numpy_net = _FailsAfter(policy.numpy_net, calls_ok=2000)   # 20 s after arming: in the climb-out
    with Simulation(SimConfig(vehicle="plane", seed=2, speedup=0, policy=policy, controller="neural")) as sim:
        ap = sim.autopilot
        events = []
        ap.events.subscribe(lambda e: events.append(e.text))
        sim.wait_until(lambda: ap.estimator.converged and not ap.prearm_failures(), timeout_s=30.0)
        assert sim.arm().ok and sim.set_mode("TAKEOFF").ok
        assert sim.wait_until(lambda: ap.controller == "neural", timeout_s=20.0)
        assert sim.wait_until(lambda: ap.controller == "pid", timeout_s=40.0)
        surfaces = ap.trace[10:13].copy()
        sim.run_for(10.0)
        roll, pitch, _ = (math.degrees(a) for a in quat_to_euler(sim.truth.quat))
    assert any(t.startswith("NN fallback: policy output not finite") for t in events)
    assert np.isfinite(surfaces).all() and ap.params["NN_ENABLE"] == 0
    assert ap.armed and -sim.truth.pos_ned_m[2] > 20.0 and abs(roll) < 50 and abs(pitch) < 30


def test_missing_corrupt_or_quad_policy_file_is_a_clear_error(tmp_path):
    """... and NN_ENABLE 1 without a policy is refused."""
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(SHIPPED.read_bytes()[:200])
    for path, why in ((tmp_path / "absent.pt", "no such file"), (corrupt, "unreadable, truncated or corrupt"),
                      (ROOT / "models" / "policies" / "default.pt", "made for vehicle 'quad', this vehicle is 'plane'")):
        with pytest.raises(PolicyFileError, match=why):
            make_plane_sim(seed=0, policy_path=path)
    with make_plane_sim(seed=0) as sim, pytest.raises(ParamError, match="no policy loaded"):
        sim.autopilot.params.set("NN_ENABLE", 1)
    env = {**os.environ, "PATH": "/usr/bin:/bin"}
    run = subprocess.run([sys.executable, "-m", "flightstack.cli", "sitl", "--vehicle", "plane", "--controller", "neural",
                          "--policy", str(corrupt), "--no-log", "--duration", "1",
                          "--mavlink", "udpin:127.0.0.1:0"],
                         capture_output=True, text=True, timeout=60, env=env, cwd=tmp_path)
    assert run.returncode == 2 and "corrupt.pt: unreadable, truncated or corrupt" in run.stderr, run.stderr
