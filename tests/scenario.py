"""SITL scenario helpers shared by the flight tests: real MuJoCo physics, real sensors, the autopilot on its own estimate."""

from __future__ import annotations

import numpy as np

from sitl.eval_scenarios import take_off
from sitl.simulation import SimConfig, Simulation, WindConfig

HOVER_HEIGHT_M = 10.0


def fly_to_hover(sim: Simulation, height_m: float = HOVER_HEIGHT_M, settle_s: float = 5.0) -> None:
    """Wait for the estimator, take off in GUIDED to ``height_m`` above home and let the hover settle."""
    ap = sim.autopilot
    assert take_off(sim, settle_s, height_m), \
        f"no {height_m:g} m hover: mode {ap.mode}, armed {ap.armed}, prearm failures {ap.prearm_failures()}"


def hover_with_events(seed: int, height_m: float, settle_s: float) -> tuple[Simulation, list[str]]:
    """A vehicle hovering at ``height_m`` after ``settle_s``, and the texts of the events from then on."""
    sim = make_sim(seed=seed)
    fly_to_hover(sim, height_m, settle_s=settle_s)
    events: list[str] = []
    sim.autopilot.events.subscribe(lambda e: events.append(e.text))
    return sim, events


def first_index(mask: np.ndarray, what: str) -> int:
    """Index of the first True in ``mask``; fails the test when there is none (``np.argmax`` would say 0)."""
    hits = np.flatnonzero(mask)
    assert hits.size, f"never: {what}"
    return int(hits[0])


def make_sim(seed: int = 1, wind: WindConfig | None = None, **kw) -> Simulation:
    return Simulation(SimConfig(seed=seed, speedup=0, wind=wind or WindConfig(), **kw))


def record(sim: Simulation, seconds: float, every_steps: int = 1):
    """Step for ``seconds``; return arrays (t_s, estimate position, truth position, truth quaternion), the
    estimate and the truth taken at the same instant (the step's sample time)."""
    n = round(seconds * 1e6 / sim.dt_us)
    t, est, truth, quat = [], [], [], []
    for i in range(n):
        sampled = sim.truth                       # the truth the sensors saw for this step's estimate
        t_s = sim.time_s
        sim.step()
        if i % every_steps == 0:
            t.append(t_s)
            est.append(sim.autopilot.state.pos_ned_m.copy())
            truth.append(sampled.pos_ned_m.copy())
            quat.append(sampled.quat.copy())
    return np.array(t), np.array(est), np.array(truth), np.array(quat)
