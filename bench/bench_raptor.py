"""How the RAPTOR foundation policy flies the Hummingbird, beside the PID cascade on the same seeds.

    python bench/bench_raptor.py [--seeds 5] [--hold 10] [--throws 100] [--hand-throws 50]

Prints one table from one run: full SITL at --speedup 0 (MuJoCo, sensors, the autopilot), RAPTOR loaded
from the start, in shadow through the take-off, engaged by NN_ENABLE 1 in a 10 m GUIDED hover.

* **hover**, on the estimate (``ekf``: sensors + filter, as it flies; --seeds seeds) and on ground truth
  (``truth``: noise-free, so one flight): RMS of the truth and of the estimate about the setpoint (3-D)
  over --hold s after engagement, the height lost on engagement (the largest truth sink in the 3 s after
  it below the mean of the 1 s before; negative: it did not sink) and the largest heading deviation from
  the setpoint. PID's row: the same seconds of the same seed, no policy loaded.
* **throws**: hovering at 10 m (RAPTOR engaged 2 s before), a random throw: roll and pitch uniform in
  ±90°, each velocity and body-rate component uniform in ±2 m/s and ±2 rad/s, position kept, heading
  kept or (second set) turned by up to ±180° (:func:`sitl.throw.draw_throw`). Recovered: 3 s later level
  within 15°, slower than 0.5 m/s and 0.5 rad/s, and no ground contact in between
  (:func:`sitl.throw.recovery_outcome`). On ground truth (--throws) the vehicle's MuJoCo state is set to
  the throw; on the estimate (--hand-throws, heading kept) a :class:`sitl.throw.Hand` throws it,
  physically, so that the IMU and the filter feel it. The same throws, one seed each, for both
  controllers; the means of the states actually thrown are printed beside. While RAPTOR flies, the
  safety monitor's envelope is opened (:data:`sitl.eval_scenarios.OPEN_ENVELOPE`: ``NN_MAX_ATT_ERR``
  180°, ``NN_MAX_RATE`` 2000°/s, ``NN_MAX_POS_ERR`` 1000 m, and ``PSC_ACCZ_MAX`` 30 so that its
  collective-thrust ceiling is full thrust), else every throw would be handed back to PID at once; a
  throw on which the monitor still trips (RAPTOR spinning past the largest ``NN_MAX_RATE``, 2000°/s)
  counts as not recovered ("handed back to PID"). The flights are :mod:`sitl.eval_scenarios`' (its
  ``throw_trial``), RAPTOR engaged in the hover rather than from boot.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

from flightstack.frames import quat_to_euler, wrap_pi
from flightstack.policy.raptor import load_raptor
from sitl.eval_scenarios import HOVER_M, ControllerSpec, engage, flew, make_sim, take_off, throw_trial
from sitl.throw import (LEVEL_MAX_RAD, RATE_MAX_RADPS, RECOVER_S, RECOVERED_RATE_RADPS, RECOVERED_SPEED_MPS,
                        SPEED_MAX_MPS, TILT_MAX_RAD, Throw, draw_throw)

CONTROLLERS = (ControllerSpec("pid"), ControllerSpec("raptor", "raptor"))
PRE_S = 1.0                      # the reference window before engagement
SINK_WINDOW_S = 3.0              # where the height lost on engagement is looked for
HOVER_SETTLE_S, THROW_SETTLE_S = 3.0, 1.0


@dataclass
class Hover:
    rms_truth_m: float
    rms_est_m: float
    sink_m: float
    yaw_dev_deg: float
    flew: bool


def hover_trial(spec: ControllerSpec, state_source: str, seed: int, hold_s: float) -> Hover:
    with make_sim(spec, seed, state_source=state_source, from_boot=False) as sim:
        ap = sim.autopilot
        assert take_off(sim, HOVER_SETTLE_S), f"{spec.label}, seed {seed}: no hover"
        sp = ap._task_sp
        steps = round(1e6 / sim.dt_us)
        before = []
        for _ in range(round(PRE_S * steps)):
            sim.step()
            before.append(sim.truth.pos_ned_m[2])
        assert engage(sim, spec), f"{spec.label}: NN_ENABLE refused"
        truth, est, yaw = [], [], []
        for _ in range(round(hold_s * steps)):
            sim.step()
            truth.append(sim.truth.pos_ned_m.copy())
            est.append(ap.state.pos_ned_m.copy())
            yaw.append(quat_to_euler(sim.truth.quat)[2])
        truth, est = np.array(truth), np.array(est)
        sink = float(np.max(truth[:round(SINK_WINDOW_S * steps), 2]) - np.mean(before))
        return Hover(float(np.sqrt(np.mean(np.sum((truth - sp.pos_ned_m) ** 2, axis=1)))),
                     float(np.sqrt(np.mean(np.sum((est - sp.pos_ned_m) ** 2, axis=1)))), sink,
                     math.degrees(max(abs(wrap_pi(y - sp.yaw_rad)) for y in yaw)), flew(sim, spec))


def throw_rows(throws: list[Throw], state_source: str, label: str) -> None:
    for spec in CONTROLLERS:
        results = [throw_trial(spec, i, throw, THROW_SETTLE_S, state_source, from_boot=False,
                               teleport=state_source == "truth") for i, throw in enumerate(throws)]
        outcomes = Counter(r["outcome"] for r in results)
        others = ", ".join(f"{why} {n}" for why, n in sorted(outcomes.items()) if why != "recovered")
        print(f"  {label:24s} {spec.label:7s} recovered {outcomes['recovered']:3d} / {len(results)}"
              f"   thrown: tilt {np.mean([r['tilt_deg'] for r in results]):4.1f}° "
              f"|v| {np.mean([r['speed_mps'] for r in results]):.2f} m/s "
              f"|ω| {np.mean([r['rate_radps'] for r in results]):.2f} rad/s (means)"
              + (f"   not: {others}" if others else ""))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="hover trials per controller and state source")
    parser.add_argument("--throws", type=int, default=100, help="random throws per controller, on ground truth")
    parser.add_argument("--hand-throws", type=int, default=50,
                        help="random throws per controller on the estimate, thrown by hand")
    parser.add_argument("--hold", type=float, default=10.0, help="seconds of hover measured after engagement")
    args = parser.parse_args()
    wall0 = time.perf_counter()
    print(f"RAPTOR ({load_raptor().card['provenance']['version']}) vs PID, Hummingbird, full SITL at speedup 0")
    print(f"\nhover at {HOVER_M:g} m, {args.hold:g} s after engagement, seeds 1..{args.seeds} on the estimate "
          "(mean, and worst seed in brackets); ground truth has no noise: one flight")
    print(f"  {'state':6s} {'ctrl':7s} {'RMS truth m':>17s} {'RMS estimate m':>17s} {'height lost m':>17s} "
          f"{'yaw dev deg':>15s}")
    for source in ("ekf", "truth"):
        seeds = range(1, args.seeds + 1) if source == "ekf" else (1,)       # truth has no noise: one flight
        for spec in CONTROLLERS:
            runs = [hover_trial(spec, source, seed, args.hold) for seed in seeds]
            assert all(r.flew for r in runs), f"{spec.label} did not fly every {source} hover to the end"
            cols = []
            for key in ("rms_truth_m", "rms_est_m", "sink_m", "yaw_dev_deg"):
                v = np.array([getattr(r, key) for r in runs])
                cols.append(f"{v.mean():8.3f} ({v.max():6.3f})")
            print(f"  {source:6s} {spec.label:7s} " + " ".join(cols))
    rng = np.random.default_rng(2025)
    throws = [draw_throw(rng, yaw_max_rad=math.pi) for _ in range(max(args.throws, args.hand_throws))]
    kept = [dataclasses.replace(t, yaw_offset_rad=0.0) for t in throws]
    print(f"\nrandom throws (roll/pitch ±{math.degrees(TILT_MAX_RAD):g}°, ±{SPEED_MAX_MPS:g} m/s, "
          f"±{RATE_MAX_RADPS:g} rad/s per axis), the same for both; recovered {RECOVER_S:g} s later: "
          f"level < {math.degrees(LEVEL_MAX_RAD):g}°, < {RECOVERED_SPEED_MPS:g} m/s, < {RECOVERED_RATE_RADPS:g} rad/s, "
          "no ground contact")
    throw_rows(kept[:args.throws], "truth", f"truth, set, {args.throws}")
    throw_rows(throws[:args.throws], "truth", f"truth, set, ±180° yaw, {args.throws}")
    throw_rows(kept[:args.hand_throws], "ekf", f"ekf, by hand, {args.hand_throws}")
    print(f"\n{time.perf_counter() - wall0:.0f} s wall")


if __name__ == "__main__":
    main()
