"""Logs → dataset: real SITL flights (flight logs, the tlog of the same flight, and its PX4 ULog export read by
pyulog) into one Parquet file."""

from __future__ import annotations

import argparse
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from mavlink_sitl import free_port
from pymavlink.dialects.v20 import ardupilotmega as m
from pyulog import ULog
from scenario import make_sim

from flightstack.cli import build_parser, main
from flightstack.frames import GRAVITY_MPS2
from flightstack.learning.dataset import DatasetError, build_dataset, load_dataset, run_dataset
from flightstack.learning.tlog_import import IMU, MODE, MOTORS, POS_VEL, QUAT, RATE, SETPOINT
from flightstack.logs.flight_log import FLIGHT_FILE, read_flight_log
from flightstack.logs.ulog_topics import TOPICS
from flightstack.mavlink.streams import DEFAULT_RATES_HZ
from flightstack.mavlink.tlog import TLOG_FILE, TlogWriter


def _fly(folder, seed: int, mavlink: bool) -> None:
    """Align, take off to 2 m in GUIDED, step 1.5 m north: about 7 s of sim time."""
    with make_sim(seed=seed, log_dir=folder) as sim:
        if mavlink:
            sim.attach_mavlink([f"udpout:127.0.0.1:{free_port()}"])
        ap = sim.autopilot
        assert sim.wait_until(lambda: ap.estimator.converged and not ap.prearm_failures(), timeout_s=15.0)
        assert sim.set_mode("GUIDED").ok and sim.arm().ok and sim.takeoff(2.0).ok
        sim.run_for(2.5)
        assert sim.goto(1.5, 0.0, ap.home_ned_m[2] - 2.0).ok
        sim.run_for(2.0)


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    root = tmp_path_factory.mktemp("dataset")
    a, b = root / "a", root / "b"
    _fly(a, seed=1, mavlink=False)
    _fly(b, seed=2, mavlink=True)
    cut = root / "cut"                                  # a.log cut in the middle of its third 1-s batch
    shutil.copytree(a, cut)
    data = (a / FLIGHT_FILE).read_bytes()
    (cut / FLIGHT_FILE).write_bytes(data[:int(len(data) * 0.55)])
    corrupt = root / "corrupt"
    shutil.copytree(a, corrupt)
    raw = bytearray((a / FLIGHT_FILE).read_bytes())
    raw[8:40] = bytes(32)                               # the schema message's header
    (corrupt / FLIGHT_FILE).write_bytes(bytes(raw))
    return {"a": a, "b": b, "cut": cut, "corrupt": corrupt, "root": root}


def _bits(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float64).view(np.uint64)


def test_logs_become_one_dataset_bit_for_bit(logs, tmp_path, capsys):
    out = tmp_path / "d.parquet"
    args = build_parser().parse_args(["dataset", str(logs["a"]), str(logs["b"]), str(logs["cut"]), "--out", str(out)])
    assert run_dataset(args) == 0
    printed = capsys.readouterr().out
    assert "3 flights" in printed and f"truncated (intact rows kept): {logs['cut']}" in printed

    ds = load_dataset(out)
    sources = [read_flight_log(logs[k]) for k in ("a", "b", "cut")]
    assert sources[2].truncated and 0 < len(sources[2]) < len(sources[0])
    assert [f["source"] for f in ds.flights] == [str(logs[k]) for k in ("a", "b", "cut")]
    assert [f["kind"] for f in ds.flights] == ["flightstack-log"] * 3
    assert [f["truncated"] for f in ds.flights] == [False, False, True]
    assert all(f["rate_hz"] == 400.0 for f in ds.flights)
    slices = ds.flight_slices()
    assert [s.stop - s.start for s in slices] == [len(s) for s in sources]
    assert slices[0].start == 0 and slices[1].start == slices[0].stop and slices[2].stop == len(ds)
    assert ds.table.schema.field("flight").type == pa.int32()
    flight = ds.column("flight")
    for i, (sl, log) in enumerate(zip(slices, sources)):
        assert np.all(flight[sl] == i)
        assert ds.flights[i]["run"] == log.run and "MOT_THST_HOVER" in log.run["params"]
        assert set(log.table.column_names) <= set(ds.table.column_names)
        for name in log.table.column_names:
            np.testing.assert_array_equal(_bits(ds.column(name)[sl]), _bits(log.column(name)), err_msg=name)
    # the cut log's rows are the intact prefix of the log it was cut from
    n_cut = len(sources[2])
    np.testing.assert_array_equal(_bits(ds.column("est_pos_d_m")[slices[2]]),
                                  _bits(sources[0].column("est_pos_d_m")[:n_cut]))
    assert np.all(np.diff(ds.column("t_s")[slices[0]]) > 0)


def test_corrupt_log_is_refused_and_nothing_written(logs, tmp_path, capsys):
    out = tmp_path / "d.parquet"
    build_dataset([logs["a"]], out)
    before = out.read_bytes()
    with pytest.raises(DatasetError, match=str(logs["corrupt"])):
        build_dataset([logs["b"], logs["corrupt"]], out)
    assert out.read_bytes() == before                   # untouched
    assert [p.name for p in tmp_path.iterdir()] == ["d.parquet"]   # no temporary left behind
    args = argparse.Namespace(logs=[logs["corrupt"]], out=tmp_path / "new.parquet")
    assert run_dataset(args) == 2
    err = capsys.readouterr().err
    assert str(logs["corrupt"]) in err and "Traceback" not in err
    assert not (tmp_path / "new.parquet").exists()
    assert run_dataset(argparse.Namespace(logs=[tmp_path / "nowhere"], out=tmp_path / "new.parquet")) == 2
    (tmp_path / "a_dir" / "inside").mkdir(parents=True)           # a write that fails at the rename
    with pytest.raises(OSError):
        build_dataset([logs["a"]], tmp_path / "a_dir")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_dir", "d.parquet"]
    pq.write_table(pa.table({"x": [1.0]}), tmp_path / "plain.parquet")
    with pytest.raises(DatasetError, match="not a flightstack-dataset/1 file"):
        load_dataset(tmp_path / "plain.parquet")


def _fresh_times(t_s: np.ndarray, msg_id: int) -> np.ndarray:
    """For each row, the time of the last message of ``msg_id`` at or before it: the endpoint streams it on
    a fixed grid of its interval in sim time (flightstack/mavlink/streams.py), starting at 0."""
    period_s = 1.0 / DEFAULT_RATES_HZ[msg_id]
    return np.floor(t_s / period_s + 1e-9) * period_s


def test_tlog_agrees_with_the_flight_log(logs, tmp_path):
    """Flight b's tlog and its flight log in one dataset, the tlog's rows against the log's at the time each
    held message was sent. Bounds: float32 fields to 1e-6 relative; RAW_IMU's integer mrad/s and milli-g to
    half a unit; SERVO_OUTPUT_RAW's whole microseconds of PWM to half of 1/1000; mode and armed exactly; the setpoints
    of POSITION_TARGET_LOCAL_NED (float32) where the position controller flew, an axis without one NaN in both."""
    ds = load_dataset(build_dataset([logs["b"], logs["b"] / TLOG_FILE], tmp_path / "d.parquet").path)
    from_log, from_tlog = ds.flight_slices()
    assert [f["kind"] for f in ds.flights] == ["flightstack-log", "tlog"] and not ds.flights[1]["truncated"]
    assert ds.flights[1]["rate_hz"] == pytest.approx(DEFAULT_RATES_HZ[m.MAVLINK_MSG_ID_ATTITUDE_QUATERNION])
    t_s, log_t_s = ds.column("t_s")[from_tlog], ds.column("t_s")[from_log]
    assert len(t_s) >= 60 and t_s[-1] > log_t_s[-1] - 0.2
    groups = [(QUAT, m.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 1e-6, 0.0),
              (RATE, m.MAVLINK_MSG_ID_ATTITUDE, 1e-6, 0.0),
              (POS_VEL, m.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e-6, 0.0),
              (IMU[:3], m.MAVLINK_MSG_ID_RAW_IMU, 1e-6, 0.5e-3),
              (IMU[3:], m.MAVLINK_MSG_ID_RAW_IMU, 1e-6, 0.5e-3 * GRAVITY_MPS2),
              (MOTORS, m.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 0.0, 0.5e-3),
              (MODE, m.MAVLINK_MSG_ID_HEARTBEAT, 0.0, 0.0)]
    for names, msg_id, rel, quantum in groups:
        rows = np.searchsorted(log_t_s, _fresh_times(t_s, msg_id) - 1e-9)
        for name in names:
            expected = ds.column(name)[from_log][rows]
            got = ds.column(name)[from_tlog]
            assert np.all(np.abs(got - expected) <= rel * np.abs(expected) + quantum + 1e-9), name
    rows = np.searchsorted(log_t_s, _fresh_times(t_s, m.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED) - 1e-9)
    flown = np.isfinite(ds.column("sp_pos_d_m")[from_log][rows])         # the position controller ran
    assert flown.sum() >= 20
    for name in SETPOINT:                                                # POSITION_TARGET_LOCAL_NED
        expected, got = ds.column(name)[from_log][rows][flown], ds.column(name)[from_tlog][flown]
        assert np.all(np.isnan(got) == np.isnan(expected)), name
        ok = np.isnan(expected) | (np.abs(got - expected) <= 1e-6 * np.abs(expected) + 1e-9)
        assert np.all(ok), name
    log_mode, log_motor = ds.column("mode")[from_log], ds.column("motor_0")[from_log]
    assert set(log_mode) == {0.0, 4.0} and ds.column("armed")[from_log].max() == 1.0    # both seen
    assert np.ptp(log_motor) > 0.3                                                       # motors moved
    assert np.all(np.isnan(ds.column("truth_pos_n_m")[from_tlog]))                      # a tlog lacks it


def test_tlog_in_a_dataset_beside_logs(logs, tmp_path):
    data = (logs["b"] / TLOG_FILE).read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[:len(data) // 2 + 5])           # mid-record
    ds_path = tmp_path / "d.parquet"
    summary = build_dataset([logs["a"], logs["b"] / TLOG_FILE, cut], ds_path)
    ds = load_dataset(ds_path)
    assert [f["kind"] for f in ds.flights] == ["flightstack-log", "tlog", "tlog"]
    assert summary.truncated == [str(cut)] and ds.flights[2]["truncated"]
    log_a, whole = ds.flight_slices()[0], ds.flight_slices()[1]
    assert set(ds.table.column_names) == set(read_flight_log(logs["a"]).table.column_names) | {"flight"}
    assert np.all(np.isnan(ds.column("truth_pos_n_m")[whole]))          # the tlog lacks it
    assert not np.any(np.isnan(ds.column("est_qw")[whole]))
    assert not np.any(np.isnan(ds.column("truth_pos_n_m")[log_a]))
    half = ds.flight_slices()[2]
    assert 0 < half.stop - half.start < whole.stop - whole.start
    np.testing.assert_array_equal(ds.column("est_qw")[half], ds.column("est_qw")[whole][:half.stop - half.start])
    garbage = tmp_path / "garbage.tlog"
    garbage.write_bytes(np.random.default_rng(0).bytes(20_000))
    with pytest.raises(DatasetError, match="garbage.tlog: no vehicle HEARTBEAT"):
        build_dataset([garbage], tmp_path / "g.parquet")


def test_tlog_messages_our_endpoint_does_not_send(tmp_path):
    """HIGHRES_IMU over RAW_IMU, ACTUATOR_OUTPUT_STATUS, POSITION_TARGET_LOCAL_NED's type_mask, and a ground
    station's traffic in the same file ignored: a tlog written with pymavlink's own encoder."""
    vehicle, gcs = m.MAVLink(None, 1, 1), m.MAVLink(None, 255, 190)
    tlog = TlogWriter(tmp_path / "x.tlog", 1, 1, epoch_us=1_700_000_000_000_000)
    q = [0.9, 0.1, -0.2, 0.3]                                          # w, x, y, z (not normalised: kept as sent)

    def put(t_us, mav, msg):
        tlog.write_raw(t_us, msg.pack(mav))

    put(0, gcs, m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    put(0, vehicle, m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                m.MAV_MODE_FLAG_SAFETY_ARMED, 5, 4, 3))
    for k in range(3):
        t_us = 100_000 * k
        put(t_us, vehicle, m.MAVLink_attitude_quaternion_message(t_us // 1000, *q, 0.1 * k, 0.2, 0.3, [0.0] * 4))
        put(t_us, gcs, m.MAVLink_attitude_quaternion_message(t_us // 1000, 1.0, 0.0, 0.0, 0.0, 9.0, 9.0, 9.0,
                                                             [0.0] * 4))
    put(50_000, vehicle, m.MAVLink_raw_imu_message(0, 0, 0, -1000, 0, 0, 0, 0, 0, 0, 0, 0))
    put(50_000, vehicle, m.MAVLink_highres_imu_message(0, 0.5, -0.25, -9.75, 0.125, 0.0625, -1.0, 0, 0, 0, 0, 0, 0,
                                                       0, 0, 0))
    put(150_000, vehicle, m.MAVLink_actuator_output_status_message(0, 4, [1500, 1250, 2000, 1000] + [0] * 28))
    put(150_000, vehicle, m.MAVLink_position_target_local_ned_message(
        0, m.MAV_FRAME_LOCAL_NED, m.POSITION_TARGET_TYPEMASK_VX_IGNORE | m.POSITION_TARGET_TYPEMASK_VY_IGNORE
        | m.POSITION_TARGET_TYPEMASK_VZ_IGNORE, 1.0, 2.0, -3.0, 0, 0, 0, 0, 0, 0, 0, 0))
    tlog.close()

    ds = load_dataset(build_dataset([tmp_path / "x.tlog"], tmp_path / "x.parquet").path)
    assert len(ds) == 3 and np.array_equal(ds.column("t_s"), [0.0, 0.1, 0.2])
    f32 = lambda v: float(np.float32(v))                               # noqa: E731 — MAVLink floats are float32
    np.testing.assert_array_equal(np.column_stack([ds.column(c) for c in QUAT]),
                                  [[f32(q[1]), f32(q[2]), f32(q[3]), f32(q[0])]] * 3)
    np.testing.assert_array_equal(ds.column("est_rate_x_radps"), [0.0, f32(0.1), f32(0.2)])
    np.testing.assert_array_equal(ds.column("mode"), [5.0] * 3)
    np.testing.assert_array_equal(ds.column("armed"), [1.0] * 3)
    imu = np.column_stack([ds.column(c) for c in IMU])
    assert np.all(np.isnan(imu[0]))                                    # before the first IMU message
    np.testing.assert_array_equal(imu[1:], [[0.125, 0.0625, -1.0, 0.5, -0.25, -9.75]] * 2)   # HIGHRES_IMU won
    motors = np.column_stack([ds.column(c) for c in MOTORS])
    assert np.all(np.isnan(motors[:2]))
    # channel k → motor MOTOR_OF_CHANNEL[k] = (1, 3, 0, 2)
    np.testing.assert_array_equal(motors[2], [1.0, 0.5, 0.0, 0.25])
    np.testing.assert_array_equal([ds.column(f"sp_pos_{a}_m")[2] for a in "ned"], [1.0, 2.0, -3.0])
    assert all(np.isnan(ds.column(f"sp_vel_{a}_mps")[2]) for a in "ned")


def test_ulog_export_opens_in_pyulog_and_reads_back_as_the_flight(logs, tmp_path):
    ulg = tmp_path / "a.ulg"
    assert main(["log", "export", str(logs["a"]), "--to", "ulog", "--out", str(ulg)]) == 0
    log = read_flight_log(logs["a"])
    parsed = ULog(str(ulg))                                    # PX4's own parser reads what we wrote
    assert not parsed.file_corruption
    assert {d.name for d in parsed.data_list} == {t.name for t in TOPICS}
    att = parsed.get_dataset("vehicle_attitude").data
    np.testing.assert_array_equal(att["timestamp"], np.round(log.column("t_s") * 1e6).astype(np.uint64))
    np.testing.assert_array_equal(att["q[0]"], log.column("est_qw").astype(np.float32))   # scalar first
    params = log.run["params"]
    name = next(k for k, v in sorted(params.items()) if isinstance(v, float) and v != 0.0)
    assert parsed.initial_parameters[name] == pytest.approx(params[name], rel=1e-6)
    assert parsed.msg_info_dict["sys_name"] == "flightstack"

    ds_path = tmp_path / "d.parquet"
    build_dataset([logs["a"], ulg], ds_path)
    ds = load_dataset(ds_path)
    assert [f["kind"] for f in ds.flights] == ["flightstack-log", "ulog"] and not ds.flights[1]["truncated"]
    assert ds.flights[1]["run"]["params"][name] == pytest.approx(params[name], rel=1e-6)
    mine, theirs = ds.flight_slices()
    assert theirs.stop - theirs.start == mine.stop - mine.start
    for column in QUAT + RATE + POS_VEL + IMU + SETPOINT:                 # float32 in ULog
        np.testing.assert_array_equal(ds.column(column)[theirs],
                                      ds.column(column)[mine].astype(np.float32).astype(np.float64), err_msg=column)
    thrust = parsed.get_dataset("actuator_motors").data["control[0]"]      # PX4's normalised thrust: speed²
    np.testing.assert_allclose(thrust, log.column("motor_0") ** 2, rtol=1e-6)
    for column in MOTORS:                                                  # back to rotor-speed fractions
        np.testing.assert_allclose(ds.column(column)[theirs], ds.column(column)[mine], rtol=1e-6, err_msg=column)
    np.testing.assert_array_equal(ds.column("armed")[theirs], ds.column("armed")[mine])
    assert 0 < ds.column("armed")[theirs].sum() < theirs.stop - theirs.start     # armed part of the flight
    assert np.all(np.isnan(ds.column("truth_pos_n_m")[theirs]))               # not a ULog topic of ours


def test_cut_or_foreign_ulog(logs, tmp_path):
    ulg = tmp_path / "a.ulg"
    assert main(["log", "export", str(logs["a"]), "--to", "ulog", "--out", str(ulg)]) == 0
    data = ulg.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[:len(data) // 2 + 7])                                # mid-message
    whole_rows = read_flight_log(logs["a"]).table.num_rows
    summary = build_dataset([cut], tmp_path / "c.parquet")
    ds = load_dataset(tmp_path / "c.parquet")
    assert 0 < len(ds) < whole_rows and summary.truncated == [str(cut)] and ds.flights[0]["truncated"]
    assert not np.any(np.isnan(ds.column("est_qw")))
    garbage = tmp_path / "garbage.ulg"
    garbage.write_bytes(np.random.default_rng(0).bytes(20_000))
    with pytest.raises(DatasetError, match="garbage.ulg: not a readable ULog"):
        build_dataset([garbage], tmp_path / "g.parquet")
    assert summary.flights == 1
