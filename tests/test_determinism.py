"""Same seed and inputs → the same flight, bit for bit, at any speedup, in gusty wind and with the MAVLink
endpoint serving its sockets, a ground station connected or not; another seed → other noise.

Every flight is a real one (asserted, so that parked vehicles cannot compare equal): it arms once the
filter has converged and climbs to 3 m. Commands go in at sim-time points (the step a sim-state condition
first holds), never at wall times, so pacing cannot move them.
"""

from __future__ import annotations

import contextlib
import time
from pathlib import Path

import numpy as np
import pytest

from flightstack.logs.flight_log import FlightLog, read_flight_log
from mavlink_sitl import Gcs
from sitl.simulation import SimConfig, Simulation, WindConfig

TAKEOFF_M = 3.0
GUSTY = WindConfig(5.0, 270.0, 2.0)


def _fly(seed: int, log_dir: Path, speedup: float = 0.0, wind: WindConfig | None = None,
         mavlink: bool = False, gcs: bool = False) -> tuple[FlightLog, float, int]:
    """Converge, arm, take off to TAKEOFF_M and hover 4 s; return the log, the wall time taken and how
    often the pacer waited for the wall clock. ``mavlink``: serve a MAVLink endpoint; ``gcs`` (with
    ``mavlink``): a pymavlink ground station on it sends a heartbeat every 0.25 s of sim time and reads the
    telemetry."""
    waits = 0
    with Simulation(SimConfig(seed=seed, speedup=speedup, wind=wind or WindConfig(), log_dir=log_dir)) as sim, \
            contextlib.ExitStack() as stack:
        if mavlink:
            endpoint = sim.attach_mavlink(["udpin:127.0.0.1:0"])
            assert sim.idle == endpoint.idle
        if gcs:
            client = stack.enter_context(Gcs(f"udpout:127.0.0.1:{endpoint.local_addresses[0][1]}"))
            received: list[str] = []

            def ground_station(sim: Simulation) -> None:
                if sim.t_us % 250_000 == 0:
                    client.heartbeat()
                    while (msg := client.conn.recv_match(blocking=False)) is not None:
                        received.append(msg.get_type())

            sim.step_hooks.append(ground_station)
        idle = sim.idle

        def counted_idle(seconds: float) -> None:
            nonlocal waits
            waits += 1
            idle(seconds)

        sim.idle = counted_idle
        ap = sim.autopilot
        wall_start_s = time.perf_counter()
        assert sim.wait_until(lambda: ap.estimator.converged and not ap.prearm_failures(), timeout_s=15), \
            f"not armable after 15 s: {ap.prearm_failures()}"
        for result in (sim.set_mode("GUIDED"), sim.arm(), sim.takeoff(TAKEOFF_M)):
            assert result.ok, result.reason
        assert sim.wait_until(lambda: sim.truth.pos_ned_m[2] < -(TAKEOFF_M - 0.2), timeout_s=10), \
            f"no take-off: truth down {sim.truth.pos_ned_m[2]:.2f} m"
        sim.run_for(4.0)
        assert ap.armed and not ap.landed
        wall_s = time.perf_counter() - wall_start_s
        if gcs:                                    # the link was live: the vehicle saw it, the GCS heard it
            assert endpoint.links and not endpoint.failsafe.lost
            assert "HEARTBEAT" in received and "ATTITUDE" in received, sorted(set(received))
    return read_flight_log(log_dir), wall_s, waits


def _assert_flew(log: FlightLog) -> None:
    texts = log.events.column("text").to_pylist()
    assert any("Arm" in t for t in texts), texts
    truth_down_m = log.column("truth_pos_d_m")
    assert abs(truth_down_m[0]) < 0.1 and truth_down_m.min() < -(TAKEOFF_M - 0.2)


def _assert_identical(a: FlightLog, b: FlightLog) -> None:
    assert len(a) == len(b) > 2000, f"{len(a)} rows against {len(b)}"
    assert a.table.column_names == b.table.column_names
    t_s = a.column("t_s")
    for name in a.table.column_names:          # bit for bit, NaN (no reading this step) included
        x, y = a.column(name), b.column(name)
        same = (x == y) | (np.isnan(x) & np.isnan(y))
        assert same.all(), f"{name} differs from t = {t_s[np.argmin(same)]:.4f} s"
    assert a.events.to_pylist() == b.events.to_pylist()


def test_same_seed_gives_identical_logs_and_other_seed_differs(tmp_path):
    a, _, _ = _fly(11, tmp_path / "a")
    b, _, _ = _fly(11, tmp_path / "b")
    c, _, _ = _fly(12, tmp_path / "c")
    for log in (a, b, c):
        _assert_flew(log)
    _assert_identical(a, b)
    n = min(a.table.num_rows, c.table.num_rows)
    gyro_a, gyro_c = a.column("imu_gyro_x_radps")[:n], c.column("imu_gyro_x_radps")[:n]
    assert not np.array_equal(gyro_a, gyro_c)
    assert a.run["seed"] == 11 and c.run["seed"] == 12
    assert "ATC_RAT_RLL_P" in a.run["params"]


@pytest.fixture(scope="module")
def gusty_reference(tmp_path_factory) -> tuple[FlightLog, float]:
    """The gusty flight as fast as possible, and its pace (sim seconds per wall second)."""
    log, wall_s, waits = _fly(21, tmp_path_factory.mktemp("gusty_ref"), wind=GUSTY)
    assert waits == 0
    _assert_flew(log)
    wind_n = log.column("wind_n_mps")
    assert np.ptp(wind_n) > 1.0 and abs(np.mean(log.column("wind_e_mps")) - 5.0) < 1.5   # gusts from the west
    return log, log.column("t_s")[-1] / wall_s


@pytest.mark.parametrize("paced, mavlink, gcs", [(True, False, False), (False, True, False),
                                                 (True, True, False), (True, True, True)],
                         ids=["paced", "mavlink", "paced+mavlink", "paced+mavlink+gcs"])
def test_gusty_flight_is_identical_paced_and_with_mavlink(gusty_reference, tmp_path, paced, mavlink, gcs):
    """Paced at an eighth of the unpaced pace, so that the pacer really waits (in the MAVLink endpoint's
    socket poll when one is attached) even if the machine gets busier after the reference."""
    reference, pace = gusty_reference
    speedup = max(1.0, pace / 8.0) if paced else 0.0
    log, wall_s, waits = _fly(21, tmp_path, speedup=speedup, wind=GUSTY, mavlink=mavlink, gcs=gcs)
    _assert_identical(reference, log)
    if paced:
        sim_s = log.column("t_s")[-1]
        assert waits > 0 and wall_s >= 0.9 * sim_s / speedup, (speedup, wall_s, waits)
    else:
        assert waits == 0
