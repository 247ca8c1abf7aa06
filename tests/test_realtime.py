"""--speedup 1 is wall-clock lockstep: the loop never runs ahead of the wall clock (by more than one pace
check) and keeps up with it; --speedup 0 never waits. Judged on the clocks of the run itself: the lag a
loaded machine may leave at the end is bounded by the longest stall the loop measurably suffered."""

from __future__ import annotations

import time

import numpy as np

from sitl.simulation import PACE_CHECK_US, SimConfig, Simulation


def _run_recording(speedup: float, sim_s: float) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Run ``sim_s`` of sim time; the wall and sim seconds elapsed after every step, and every wait the
    pacer asked for (``sim.idle`` wraps the real sleep)."""
    with Simulation(SimConfig(seed=1, speedup=speedup)) as sim:
        walls, sims, waits = [], [], []
        sleep = sim.idle

        def idle(seconds: float) -> None:
            waits.append(seconds)
            sleep(seconds)

        sim.idle = idle
        wall0 = time.perf_counter()
        sim.step_hooks.append(lambda s: (walls.append(time.perf_counter() - wall0), sims.append(s.time_s)))
        sim.run_for(sim_s)
    return np.array(walls), np.array(sims), waits


def test_speedup_1_tracks_wall_clock():
    wall_s, sim_s, waits = _run_recording(1.0, 10.0)
    lead_s = sim_s - wall_s
    assert lead_s.max() <= PACE_CHECK_US * 1e-6, lead_s.max()           # never ahead of the wall clock
    stall_s = np.diff(wall_s).max()                                        # the longest wall gap between steps
    assert -lead_s[-1] <= 0.02 * wall_s[-1] + stall_s, (lead_s[-1], wall_s[-1], stall_s)   # kept up with it
    assert waits                                                           # by waiting


def test_speedup_0_never_waits():
    wall_s, sim_s, waits = _run_recording(0.0, 5.0)
    assert waits == [] and sim_s[-1] == 5.0
    assert sim_s[-1] / wall_s[-1] > 1.0                                    # so it runs faster than real time
