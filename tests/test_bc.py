"""Behaviour cloning of the PID (flightstack/learning/bc.py): the relabeller is the PID, the observations
are the runtime's, a small fit learns, and the shipped position..rate policy flies the SITL."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from flightstack.learning.bc import (COMMAND_COLUMNS, demonstrations, fit_bc, flight_from_log,
                                     flights_from_dataset, relabel, span_from_name, span_inputs, vehicle_states)
from flightstack.learning.dataset import build_dataset
from flightstack.policy.observations import BUILDERS
from flightstack.policy.policy_file import load_policy
from scenario import fly_to_hover, make_sim
from sitl.dagger import evaluate_attitude_step, fly_training_flight

POLICIES = Path(__file__).resolve().parents[1] / "models" / "policies"
SHIPPED = POLICIES / "position_rate.pt"
SHIPPED_ATTITUDE = POLICIES / "attitude_rate.pt"


@pytest.fixture(scope="module")
def pid_log(tmp_path_factory) -> Path:
    """A PID flight (take-off, two GUIDED legs with a heading change, landing) with the shipped policy
    in shadow, so that its log also holds the observation the runtime built (``nn_obs_*``)."""
    torch.set_num_threads(1)
    folder = tmp_path_factory.mktemp("bc") / "pid"
    with make_sim(seed=11, policy_path=SHIPPED, log_dir=folder) as sim:
        ap = sim.autopilot
        fly_to_hover(sim, settle_s=1.0)
        hover = ap.state.pos_ned_m.copy()
        assert ap.goto(hover + np.array([4.0, -2.0, -1.5]), 4.0, 1.2).ok
        sim.run_for(4.0)
        assert ap.goto(hover, 2.0, -0.5).ok
        sim.run_for(3.0)
        assert sim.land().ok
        assert sim.wait_until(lambda: not ap.armed, timeout_s=30.0)
    return folder


@pytest.mark.parametrize("span_name", ["position..rate", "attitude..rate", "position..mixer"])
def test_relabel_reproduces_the_pids_logged_commands(pid_log, span_name):
    flight = flight_from_log(pid_log)
    span = span_from_name(span_name)
    labels = relabel(flight, span)
    logged = np.column_stack([flight.column(c) for c in COMMAND_COLUMNS[span.output]])
    air = (flight.column("armed") == 1) & (flight.column("landed") == 0)
    assert air.sum() > 5000
    assert np.isfinite(labels[air]).all()
    err = np.abs(labels[air] - logged[air]).max()
    assert err < 1e-9, f"{span_name}: relabelled command differs from the logged PID's by {err:.3g}"


def test_training_observations_are_the_runtimes(pid_log):
    """The observation bc.py builds from the log equals the one the runtime built in flight (shadow)."""
    flight = flight_from_log(pid_log)
    states, inputs = vehicle_states(flight), span_inputs(flight, "position")
    builder = BUILDERS["position_v1"]
    called = np.flatnonzero((flight.column("nn_called") == 1) & np.array([s is not None for s in inputs]))
    logged = np.column_stack([flight.column(f"nn_obs_{k}") for k in range(builder.size(4))])
    ours = np.array([builder.build(states[i], inputs[i], logged[i, -4:]) for i in called])
    assert len(called) > 1000
    assert np.abs(ours - logged[called]).max() < 1e-12


def test_a_dataset_gives_the_same_demonstrations_as_its_log(pid_log, tmp_path):
    build_dataset([pid_log], tmp_path / "one.parquet")
    (from_dataset,) = flights_from_dataset(tmp_path / "one.parquet")
    span = span_from_name("position..rate")
    a = demonstrations([flight_from_log(pid_log)], span, stride=20)
    b = demonstrations([from_dataset], span, stride=20)
    assert len(a.obs) > 100
    np.testing.assert_array_equal(a.obs, b.obs)
    np.testing.assert_array_equal(a.actions, b.actions)


def test_small_bc_run_learns_and_saves_a_loadable_policy(pid_log, tmp_path):
    noisy = tmp_path / "noisy"
    fly_training_flight(noisy, seed=21, legs=2, noise_radps=1.0)
    flights = [flight_from_log(pid_log), flight_from_log(noisy)]
    config = {"span": "position..rate", "hidden": [32], "epochs": 8, "batch_size": 256, "lr": 3e-3,
              "stride": 4, "name": "bc_test"}
    fit = fit_bc(config, tmp_path / "out", seed=3, flights=flights, progress=False)
    print(f"BC: validation loss {fit.initial_val_loss:.3f} -> {fit.val_loss:.3f}")
    # normalised MSE on the held-out tail of each flight; measured 3.9 (untrained) → 0.27
    assert fit.val_loss < 0.2 * fit.initial_val_loss, (fit.initial_val_loss, fit.val_loss)
    policy = load_policy(fit.path, vehicle="quad", span="position..rate")
    prov = policy.card["provenance"]
    assert prov["seed"] == 3 and prov["config"]["epochs"] == 8 and prov["val_loss"] == fit.val_loss
    assert prov["wall_time_s"] > 0 and len(prov["data"]) == 2
    assert (tmp_path / "out" / "learning_curve.png").stat().st_size > 0
    demos = demonstrations(flights[:1], span_from_name("position..rate"), stride=40)
    assert np.isfinite(np.array([policy.act(o) for o in demos.obs])).all()


@pytest.fixture(scope="module")
def policy_flight(tmp_path_factory) -> dict:
    """The shipped position..rate policy flying take-off and a 5 s GUIDED hover at 10 m (logged)."""
    folder = tmp_path_factory.mktemp("bc") / "neural"
    with make_sim(seed=12, policy_path=SHIPPED, controller="neural", log_dir=folder) as sim:
        ap = sim.autopilot
        fly_to_hover(sim, settle_s=2.0)
        target = ap.tasks[ap.mode].update(ap._context(), 0.0).pos_ned_m.copy()
        err, neural = [], []
        for _ in range(round(5.0 * 1e6 / sim.dt_us)):
            sim.step()
            err.append(np.linalg.norm(ap.state.pos_ned_m - target))
            neural.append(ap.controller == "neural")
        texts = [e.text for e in ap.events.history]
    return {"log": folder, "err": np.array(err), "neural": neural, "texts": texts}


def test_shipped_policy_flies_guided_hover_from_takeoff(policy_flight):
    """It flies from the first takeoff, with no fallback to PID, and holds the hover on the estimate."""
    texts = policy_flight["texts"]
    assert all(policy_flight["neural"]) and not any(t.startswith("NN fallback") for t in texts), texts
    rms = float(np.sqrt(np.mean(np.square(policy_flight["err"]))))
    assert rms < 0.1, rms           # measured (seed 12): 0.034 m; PID 0.043 m on the same seed


def test_a_policy_flown_log_is_relabelled_from_the_policys_own_inputs(policy_flight):
    """DAgger's input: where the policy flew (no PID setpoints below the position loop were computed),
    the position setpoint reconstructed from the log, moved by the logged setpoint trim, rebuilds the
    policy's own logged observations, and every step it flew gets the PID's label."""
    flight = flight_from_log(policy_flight["log"])
    flown = flight.column("controller") == 1
    states, inputs = vehicle_states(flight), span_inputs(flight, "position")
    builder = BUILDERS["position_v1"]
    called = np.flatnonzero(flown & (flight.column("nn_called") == 1))
    logged = np.column_stack([flight.column(f"nn_obs_{k}") for k in range(builder.size(4))])
    assert len(called) > 1000 and all(inputs[i] is not None for i in called)
    trim = np.column_stack([flight.column(f"nn_trim_{a}_m") for a in "ned"])
    assert np.abs(trim[called]).max() > 1e-4                     # the trim was at work
    ours = np.array([builder.build(states[i], replace(inputs[i], pos_ned_m=inputs[i].pos_ned_m + trim[i]),
                                   logged[i, -4:]) for i in called])
    assert np.abs(ours - logged[called]).max() < 1e-12
    labels = relabel(flight, span_from_name("position..rate"))
    assert np.isfinite(labels[flown]).all()


def test_shipped_attitude_policy_tracks_the_10deg_roll_step_like_pid():
    """The shipped attitude..rate policy on the 10° roll step (tests/test_quad_flight.py's): RMS attitude
    error within 10 % of PID's on the same seed (measured: 2.77° against PID's 2.84°)."""
    pid = evaluate_attitude_step(None, seed=5)
    policy = evaluate_attitude_step(SHIPPED_ATTITUDE, seed=5)
    assert policy.neural_fraction == 1.0
    assert policy.rms_error_deg <= 1.1 * pid.rms_error_deg, (policy, pid)
