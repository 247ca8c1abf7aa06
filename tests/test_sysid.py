"""System identification from SITL logs: every figure within 10 % of the MJCF's, from logged motor
commands, IMU and estimate alone (truth columns refused); a clearly worse fit on wrong data; figures the
flights do not determine flagged; the CLI on a mixed corpus (wind and disturbed spans left out); and the
identified model (plus a learned residual) replayed
open loop against MuJoCo's truth."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from flightstack.cli import build_parser, main as cli_main
from flightstack.learning.batched_quad import BatchedQuad
from flightstack.learning.dataset import build_dataset
from flightstack.learning.randomisation import Randomisation
from flightstack.learning.residual_dynamics import open_loop, residual_samples, train_residual
from flightstack.learning.sysid import KnownFigures, SysidData, identify, motor_lag
from flightstack.learning.sysid_cli import POORLY_DETERMINED, read_sources, rigid_body_flights, run_sysid
from flightstack.logs.flight_log import read_flight_log
from sitl.corpus import THROW_S, generate_corpus, plan_corpus
from sitl.quad_mujoco import QuadMujoco

TOLERANCE = 0.10
HORIZON_STEPS = 400             # 1 s open loop
REFERENCE = QuadMujoco().params.quad_model()
KNOWN = KnownFigures(REFERENCE.mass_kg, REFERENCE.arm_length_m, REFERENCE.max_rotor_speed_radps)


SEED = 237                      # flight 0 identifies; flight 1 calm, two throws then a payload; flight 2 in wind


@pytest.fixture(scope="module")
def corpus_dir(tmp_path_factory):
    """A three-flight corpus of 30 s flights: the identification manoeuvre, a disturbed one, one in wind."""
    root = tmp_path_factory.mktemp("sysid") / "corpus"
    generate_corpus(root, 3, SEED, 30.0)
    return root


@pytest.fixture(scope="module")
def log_dir(corpus_dir):
    """The identification flight: wind-free, takeoff to 5 m, 24 s of the excitation manoeuvre."""
    return corpus_dir / "flight_000"


def _columns_without_truth(log):
    def column(name: str) -> np.ndarray:
        assert not name.startswith(("truth_", "wind_")), f"identification read {name}"
        return log.column(name)
    return column


@pytest.fixture(scope="module")
def identified(log_dir):
    log = read_flight_log(log_dir)
    data = SysidData.from_columns(_columns_without_truth(log), log.run["physics_dt_us"] * 1e-6)
    return data, identify([data], KNOWN)


def _figures(m) -> dict[str, float]:
    return {"thrust_to_mass_mps2": m.thrust_to_mass_mps2, "thrust_coeff": m.thrust_coeff,
            "inertia_xx": m.inertia_kgm2[0], "inertia_yy": m.inertia_kgm2[1], "inertia_zz": m.inertia_kgm2[2],
            "moment_coeff_m": m.moment_coeff_m, "motor_tau_up_s": m.motor_tau_up_s,
            "motor_tau_down_s": m.motor_tau_down_s, "rotor_drag_coeff": m.rotor_drag_coeff}


def _errors(model) -> dict[str, float]:
    ref = _figures(REFERENCE)
    return {k: (v - ref[k]) / ref[k] for k, v in _figures(model).items()}


def test_every_identified_figure_within_10pct_of_the_mjcf(identified):
    data, ident = identified
    assert ident.samples * data.dt_s >= 20.0                  # airborne seconds actually used
    errors = _errors(ident.model())
    assert all(abs(e) <= TOLERANCE for e in errors.values()), errors
    assert ident.delay_s == pytest.approx(data.dt_s)            # the IMU answers a command one step later
    assert ident.rms_accel_z_mps2 < 0.05                        # about the accelerometer's white noise


def test_permuted_motor_columns_give_a_clearly_worse_fit(identified):
    data, ident = identified
    wrong = SysidData(data.dt_s, data.motor[:, [1, 2, 3, 0]], data.gyro_frd_radps, data.accel_frd_mps2,
                      data.vel_ned_mps, data.quat, data.airborne)
    bad = identify([wrong], KNOWN)
    assert bad.rms_angular_per_mass > 3.0 * ident.rms_angular_per_mass, (bad.rms_angular_per_mass,
                                                                        ident.rms_angular_per_mass)
    errors = _errors(bad.model())
    assert max(abs(e) for e in errors.values()) > TOLERANCE, errors


def test_without_yaw_motion_inertia_zz_and_k_m_are_flagged_not_guessed(identified):
    """Yaw alone fixes only I_zz / k_m; I_zz itself needs yaw rate together with roll/pitch rate."""
    data, ident = identified
    calm = dataclasses.replace(data, airborne=data.airborne & (np.abs(data.gyro_frd_radps[:, 2]) < 0.05))
    weak = identify([calm], KNOWN)
    assert weak.rel_std_err["inertia_zz"] > POORLY_DETERMINED < weak.rel_std_err["moment_coeff_m"], weak.rel_std_err
    assert ident.rel_std_err["inertia_zz"] < POORLY_DETERMINED > ident.rel_std_err["moment_coeff_m"]
    m = weak.model()
    ratio = m.inertia_kgm2[2] / m.moment_coeff_m
    assert ratio == pytest.approx(REFERENCE.inertia_kgm2[2] / REFERENCE.moment_coeff_m, rel=TOLERANCE)
    assert m.inertia_kgm2[0] == pytest.approx(REFERENCE.inertia_kgm2[0], rel=TOLERANCE)


def test_cli_on_a_mixed_corpus_dataset_fits_only_what_the_rigid_body_model_holds(corpus_dir, tmp_path, capsys):
    """``flightstack sysid`` on a whole corpus's dataset: the flight in wind skipped (run metadata), the
    disturbed flight's throws and payload left out (its ``Disturbance:`` events, carried by the dataset),
    each said on stderr, and every figure within 10 % of the MJCF's; fitting all of it instead is far off."""
    plan = [s for _, s in plan_corpus(3, SEED, 30.0)]                  # what this test relies on
    assert plan[0].manoeuvre == "sysid" and plan[1].wind_mps == 0 < plan[2].wind_mps
    assert len(plan[1].throws) == 2 and all(t.t_s < plan[1].payload_t_s for t in plan[1].throws)
    dataset = tmp_path / "corpus.parquet"
    build_dataset([corpus_dir], dataset)
    out = tmp_path / "sysid.json"
    assert cli_main(["sysid", str(dataset), "--json", str(out)]) == 0      # beside the MJCF's figures
    printed = capsys.readouterr()
    assert "2 of 3 flights" in printed.out and "inertia_zz_kgm2" in printed.out and "(given)" in printed.out
    err = printed.err.splitlines()
    assert [line for line in err if "flight_002" in line] == [
        f"flightstack sysid: skipped {dataset} ({corpus_dir / 'flight_002'}): flown in wind "
        f"({plan[2].wind_mps:.1f} m/s, gusts {plan[2].gust_mps:.1f} m/s); the fit needs still air"]
    left_out = [line.split("left out ", 1)[1] for line in err if "flight_001" in line]
    expected = [f"{t.t_s - 0.5:.2f} s to {t.t_s + THROW_S + 0.5:.2f} s: Disturbance: throw" for t in plan[1].throws]
    expected.append(f"{plan[1].payload_t_s - 0.5:.2f} s to the end: Disturbance: payload")
    assert len(left_out) == 3 and all(line.startswith(e) for line, e in zip(left_out, expected)), (left_out, expected)
    assert not any("flight_000" in line for line in err)
    doc = json.loads(out.read_text())
    assert doc["flights_used"] == [f"{dataset} ({corpus_dir / f})" for f in ("flight_000", "flight_001")]
    identified = [f for f in doc["figures"] if f["kind"] == "identified" and f["reference"] is not None
                  and not f["name"].startswith("fuselage_drag")]    # beyond the list; flagged in hover
    assert len(identified) == 11           # the figures, and the rolling moment the CLI compares too
    assert any(f["name"].startswith("fuselage_drag") and f["reference"] for f in doc["figures"])
    assert all(f["rel_std_err"] is None or f["rel_std_err"] < POORLY_DETERMINED for f in identified), identified
    assert all(abs(f["error_pct"]) <= 100 * TOLERANCE for f in identified), identified
    # the log folders themselves give the same selection
    from_logs, _, _ = rigid_body_flights(read_sources([corpus_dir]))
    from_dataset, _, _ = rigid_body_flights(read_sources([dataset]))
    assert [f.airborne.tolist() for f in from_logs] == [f.airborne.tolist() for f in from_dataset]
    everything = identify([s.data for s in read_sources([dataset])], KNOWN)     # no skipping: wrong
    errors = _errors(everything.model())
    assert max(abs(e) for e in errors.values()) > 2 * TOLERANCE, errors
    assert cli_main(["sysid", str(tmp_path / "missing")]) == 2
    assert run_sysid(build_parser().parse_args(["sysid", str(corpus_dir / "flight_000")]), None) == 2   # no mass
    assert "mass_kg must be given" in capsys.readouterr().err


def _truth(log, name: str, axes: str) -> np.ndarray:
    return np.stack([log.column(name.format(a)) for a in axes], axis=1)


def _open_loop_errors(log, data, ident, starts, residual=None, aero=False) -> dict[str, float]:
    """Median error against MuJoCo's truth after one step and after 1 s of replaying the logged commands
    from the truth state: position (m), attitude (deg)."""
    tp, tv = _truth(log, "truth_pos_{}_m", "ned"), _truth(log, "truth_vel_{}_mps", "ned")
    tq, tr = _truth(log, "truth_q{}", "xyzw"), _truth(log, "truth_rate_{}_radps", "xyz")
    model = ident.model()
    if not aero:
        model = dataclasses.replace(model, fuselage_drag_kgpm=0.0, rolling_moment_coeff=0.0)
    rotor = motor_lag(data.motor, model.motor_tau_up_s, model.motor_tau_down_s, data.dt_s) * model.max_rotor_speed_radps
    quad = BatchedQuad(model, len(starts), data.dt_s, Randomisation.none())

    def f32(a: np.ndarray) -> torch.Tensor:
        return torch.tensor(a, dtype=torch.float32)
    # truth row k is the state the step of command row k starts from; the rotors are where row k − 1 left them
    quad.reset(torch.arange(len(starts)), f32(tp[starts]), f32(tv[starts]), f32(tq[starts]), f32(tr[starts]),
               f32(rotor[starts - 1]))
    out = open_loop(quad, f32(np.stack([data.motor[starts + k] for k in range(HORIZON_STEPS)])), residual)
    errors = {}
    for k in (1, HORIZON_STEPS):
        rows = starts + k
        errors[f"pos_{k}"] = float(np.median(np.linalg.norm(out["pos_ned_m"][k - 1].numpy() - tp[rows], axis=1)))
        dot = np.abs(np.sum(out["quat"][k - 1].numpy() * tq[rows], axis=1)).clip(max=1.0)
        errors[f"att_deg_{k}"] = float(np.median(np.degrees(2 * np.arccos(dot))))
        errors[f"rate_{k}"] = float(np.median(np.linalg.norm(out["rate_frd_radps"][k - 1].numpy() - tr[rows], axis=1)))
    return errors


def test_identified_model_and_learned_residual_open_loop_against_mujoco(log_dir, identified):
    """The identified model replays the logged commands close to MuJoCo's truth; a residual MLP trained
    on the first 60 % of the flight (IMU minus QuadModel's physics) cuts the 1-s open-loop error of the
    QuadModel alone on the last 40 %."""
    torch.set_num_threads(1)
    data, ident = identified
    log = read_flight_log(log_dir)
    n = len(data.airborne)
    split = int(0.6 * n)
    train = dataclasses.replace(data, airborne=data.airborne & (np.arange(n) < split))
    residual = train_residual([residual_samples(train, ident)], seed=0, iterations=600, batch=256, hidden=(32, 32))
    rows = np.flatnonzero(data.airborne & (np.arange(n) >= split) & (np.arange(n) + HORIZON_STEPS < n))
    starts = rows[::100][data.airborne[rows[::100] + HORIZON_STEPS]]
    assert len(starts) >= 20
    full = _open_loop_errors(log, data, ident, starts, aero=True)
    assert full["pos_400"] < 0.02 and full["att_deg_400"] < 0.5, full
    bare = _open_loop_errors(log, data, ident, starts)
    learned = _open_loop_errors(log, data, ident, starts, residual)
    assert learned["rate_1"] < 0.5 * bare["rate_1"], (learned, bare)
    assert learned["pos_400"] < 0.5 * bare["pos_400"] and learned["att_deg_400"] < 0.5 * bare["att_deg_400"], \
        (learned, bare)
