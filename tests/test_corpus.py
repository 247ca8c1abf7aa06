"""The corpus generator: seeded PID flights in the full SITL, deterministic, excited by their scenarios, an
identification flight first, and every disturbance logged as an event that the dataset carries."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flightstack.cli import build_parser
from flightstack.learning.dataset import build_dataset, load_dataset
from flightstack.logs.disturbances import disturbances
from flightstack.logs.flight_log import read_flight_log
from sitl.corpus import (CORPUS_FILE, SYSID_HEIGHT_M, THROW_S, generate_corpus, plan_corpus, run_corpus,
                         vehicle_params)
from sitl.excitation import MANOEUVRE_S

SEED, OTHER_SEED, DURATION_S = 6, 2, 14.0     # SEED: identification; a circuit in wind: throw, payload, throw


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    root = tmp_path_factory.mktemp("corpus")
    runs = {"a": generate_corpus(root / "a", 2, SEED, DURATION_S),
            "b": generate_corpus(root / "b", 2, SEED, DURATION_S)}
    parser = build_parser()
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):                         # the CLI front end
        assert run_corpus(parser.parse_args(["corpus", "--out", str(root / "other"), "--flights", "1",
                                             "--seed", str(OTHER_SEED), "--duration", str(DURATION_S)])) == 0
    assert "flight_000: " in printed.getvalue() and ", sysid, 5.0 m\n1 flights, " in printed.getvalue()
    runs["other"] = [root / "other" / "flight_000"]
    datasets = {k: load_dataset(build_dataset([root / k], root / f"{k}.parquet").path) for k in runs}  # the folder
    listing = json.loads((root / "a" / CORPUS_FILE).read_text())["flights"]
    return runs, datasets, listing


def test_same_seed_same_corpus_other_seed_another(corpus):
    runs, ds, listing = corpus
    assert [p.name for p in runs["a"]] == ["flight_000", "flight_001"]
    assert ds["a"].table.column_names == ds["b"].table.column_names
    for name in ds["a"].table.column_names:                            # bit for bit, NaNs in place
        a, b = ds["a"].column(name), ds["b"].column(name)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), name
    assert [f["run"] for f in ds["a"].flights] == [f["run"] for f in ds["b"].flights]
    assert len(ds["a"].flight_slices()) == 2 and listing[1]["sim_s"] == pytest.approx(DURATION_S)
    assert listing[0]["sim_s"] > MANOEUVRE_S > DURATION_S
    first_a, first_other = ds["a"].flight_slices()[0], ds["other"].flight_slices()[0]
    assert ds["a"].flights[0]["run"]["seed"] != ds["other"].flights[0]["run"]["seed"]
    assert not np.array_equal(ds["a"].column("est_pos_n_m")[first_a], ds["other"].column("est_pos_n_m")[first_other])


def test_scenarios_are_drawn_from_the_seed(corpus):
    _, _, listing = corpus
    kinds = [(s.manoeuvre, len(s.throws), s.payload_t_s is not None, s.wind_mps > 0)
             for _, s in plan_corpus(2, SEED, DURATION_S)]
    assert kinds == [("sysid", 0, False, False), ("circuit", 2, True, True)]   # what the checks below rely on
    assert [e["scenario"]["manoeuvre"] for e in listing] == ["sysid", "circuit"]
    assert [s.manoeuvre for _, s in plan_corpus(9, OTHER_SEED, DURATION_S)][::4] == ["sysid"] * 3
    assert plan_corpus(2, SEED, DURATION_S)[1] == plan_corpus(3, SEED, DURATION_S)[1]   # a longer corpus: same flights
    assert plan_corpus(2, SEED, DURATION_S) == plan_corpus(2, SEED, DURATION_S)
    assert plan_corpus(2, SEED, DURATION_S) != plan_corpus(2, OTHER_SEED, DURATION_S)


def test_throws_are_physical_and_sensed(corpus):
    """During a throw the accelerometer reads the applied force, rotated into the body, over the mass (the
    thrust barely changes in its first steps), and the gyro changes by most of the applied rate impulse in the
    first steps (later the rate loop fights roll and pitch back)."""
    runs, _, listing = corpus
    params = vehicle_params()
    inertia = np.array(params.inertia_kgm2)
    entry = listing[1]
    log = read_flight_log(runs["a"][1])
    t_s = log.column("t_s")
    gyro = np.column_stack([log.column(f"imu_gyro_{a}_radps") for a in "xyz"])
    accel = np.column_stack([log.column(f"imu_accel_{a}_mps2") for a in "xyz"])
    quat = np.column_stack([log.column(f"truth_q{a}") for a in "xyzw"])
    s = entry["scenario"]
    for throw in s["throws"]:
        k = int(np.searchsorted(t_s, throw["t_s"] - 1e-9))    # the step it starts on; the IMU sees it a step later
        mass = params.mass_kg + (s["payload_kg"] if s["payload_t_s"] < throw["t_s"] else 0.0)
        for j in range(k + 1, k + 4):
            expected = Rotation.from_quat(quat[j]).inv().apply(throw["force_ned_n"]) / mass
            assert np.linalg.norm(accel[j] - accel[k - 1] - expected) < 0.05 * np.linalg.norm(expected) + 0.1
        n = 3                     # steps sensed before the rate loop's answer is through the motor lag
        impulse = np.array(throw["torque_frd_nm"]) * n * (t_s[1] - t_s[0]) / inertia
        change = gyro[k + n] - gyro[k - 1]
        assert np.linalg.norm(change) > 0.5 * np.linalg.norm(impulse)
        assert change @ impulse > 0.9 * np.linalg.norm(change) * np.linalg.norm(impulse)
    assert np.all(log.column("truth_pos_d_m")[t_s > 6.0] < -1.0)      # thrown, not grounded


def test_payload_shows_in_hover_thrust_and_motors(corpus):
    runs, _, listing = corpus
    mass_kg = vehicle_params().mass_kg
    for folder, entry in zip(runs["a"][1:], listing[1:]):
        log, s = read_flight_log(folder), entry["scenario"]
        t_s, hover = log.column("t_s"), log.column("hover_thrust")
        motors = np.mean([log.column(f"motor_{i}") for i in range(4)], axis=0)
        ratio = (mass_kg + s["payload_kg"]) / mass_kg                  # thrust ∝ weight, command² ∝ thrust
        before = (t_s > s["payload_t_s"] - 1.0) & (t_s < s["payload_t_s"])
        after = (t_s > s["payload_t_s"] + 1.0) & (t_s < s["payload_t_s"] + 2.5)
        assert hover[after].mean() / hover[before].mean() - 1.0 > 0.35 * (ratio - 1.0)
        assert (motors[after].mean() / motors[before].mean()) ** 2 - 1.0 > 0.5 * (ratio - 1.0)


def test_disturbances_are_logged_as_events_and_carried_by_the_dataset(corpus):
    """Each throw (with its span) and the payload (lasting) is an event in the flight's own log at the step
    it first acts on; the identification flight has none, and no wind; the dataset carries the events."""
    runs, ds, listing = corpus
    s = listing[1]["scenario"]
    log = read_flight_log(runs["a"][1])
    step_s = log.run["physics_dt_us"] * 1e-6
    found = disturbances(log.events.to_pylist())
    assert [(d.kind, d.span_s) for d in found] == [("throw", THROW_S), ("payload", np.inf), ("throw", THROW_S)]
    starts = sorted([t["t_s"] for t in s["throws"]] + [s["payload_t_s"]])
    assert all(0 <= d.t_s - t < step_s + 1e-9 for d, t in zip(found, starts)), (found, starts)
    assert f"+{s['payload_kg']:.3f} kg" in found[1].text
    assert log.run["wind"]["speed_mps"] == pytest.approx(s["wind_mps"])
    calm = read_flight_log(runs["a"][0])
    assert not disturbances(calm.events.to_pylist()) and calm.run["wind"]["speed_mps"] == 0.0
    assert [f["events"] for f in ds["a"].flights] == [calm.events.to_pylist(), log.events.to_pylist()]


def test_identification_flight_flies_the_excitation(corpus):
    """Yaw turns, then rolling/pitching past 15° while yawing fast, from its height, never near the ground."""
    runs, _, _ = corpus
    log = read_flight_log(runs["a"][0])
    gyro_z, t_s = log.column("imu_gyro_z_radps"), log.column("t_s")
    roll, pitch, _ = Rotation.from_quat(np.column_stack([log.column(f"est_q{a}") for a in "xyzw"])).as_euler(
        "xyz").T
    tilt_deg = np.degrees(np.maximum(np.abs(roll), np.abs(pitch)))
    assert np.any((np.abs(gyro_z) > 1.0) & (tilt_deg < 3.0))          # yaw turns in the steps
    sweep = (np.abs(gyro_z) > 1.2) & (tilt_deg > 15.0)
    assert sweep.sum() * (t_s[1] - t_s[0]) > 1.0
    airborne = log.column("landed") < 0.5
    height_m = log.column("est_pos_d_m")[0] - log.column("est_pos_d_m")
    assert height_m[airborne & (t_s > 10.0)].min() > SYSID_HEIGHT_M - 2.5
