"""How the RAPTOR foundation policy flies the Hummingbird, beside the PID cascade on the same seeds.

    python bench/bench_raptor.py [--seeds 5] [--hold 10] [--throws 100] [--hand-throws 50]

Prints one table from one run: full SITL at --speedup 0 (MuJoCo, sensors, the autopilot), RAPTOR loaded
from the start, in shadow through the take-off, engaged by NN_ENABLE 1 in a 10 m GUIDED hover.

* **hover**, on the estimate (``ekf``: sensors + filter, as it flies; --seeds seeds) and on ground truth
  (``truth``: noise-free, so one flight): RMS of the truth and of the estimate about the setpoint (3-D)
  over --hold s after engagement, the height lost on engagement (the largest truth sink in the 3 s after
  it below the mean of the 1 s before; negative: it did not sink) and the largest heading deviation from
  the setpoint. PID's row: the same seconds of the same seed, RAPTOR only in shadow.
* **throws**: hovering at 10 m (RAPTOR engaged 2 s before), a random throw: roll and pitch uniform in
  ±90°, each velocity and body-rate component uniform in ±2 m/s and ±2 rad/s, position kept, heading
  kept or (second set) turned by up to ±180°. Recovered: 3 s later level within 15°, slower than
  0.5 m/s and 0.5 rad/s, and no ground contact in between. On ground truth (--throws) the vehicle's
  MuJoCo state is set to the throw; on the estimate (--hand-throws, heading kept) a :class:`Hand` throws
  it, physically, so that the IMU and the filter feel it. The same throws, one seed each, for both
  controllers; the means of the states actually thrown are printed beside. While RAPTOR flies, the
  safety monitor's envelope is opened (``NN_MAX_ATT_ERR`` 180°, ``NN_MAX_RATE`` 2000°/s,
  ``NN_MAX_POS_ERR`` 1000 m, and ``PSC_ACCZ_MAX`` 30 so that its collective-thrust ceiling is full
  thrust), else every throw would be handed back to PID at once; a throw on which the monitor still
  trips (RAPTOR spinning past the largest ``NN_MAX_RATE``, 2000°/s) counts as not recovered.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from scenario import fly_to_hover, make_sim  # noqa: E402  (the tests' SITL helpers)

from flightstack.control.attitude import attitude_error_rotvec  # noqa: E402
from flightstack.frames import quat_from_euler, quat_to_dcm, quat_to_euler, wrap_pi  # noqa: E402
from flightstack.policy.raptor import load_raptor  # noqa: E402
from sitl.simulation import Simulation  # noqa: E402
from sitl.vehicle import TruthState  # noqa: E402

CONTROLLERS = ("pid", "raptor")
HOVER_M = 10.0
PRE_S = 1.0                      # the reference window before engagement
SINK_WINDOW_S = 3.0              # where the height lost on engagement is looked for
THROW_LEAD_S = 2.0               # RAPTOR flies this long before a throw
RECOVER_S = 3.0
LEVEL_DEG, SPEED_MPS, RATE_RADPS = 15.0, 0.5, 0.5
THROW_TILT_DEG, THROW_SPEED_MPS, THROW_RATE_RADPS = 90.0, 2.0, 2.0
HAND_TILT_S, HAND_FLING_S = 0.5, 0.03
HAND_POS_KP, HAND_POS_KD = 400.0, 40.0          # 1/s², 1/s: the hand's grip (per unit mass)
HAND_ATT_KP, HAND_ATT_KD = 2500.0, 100.0        # 1/s², 1/s (per unit inertia)
HAND_FLING_K = 400.0                            # 1/s: velocity and rate tracking while it flings
_NED_TO_MJ = np.diag([1.0, -1.0, -1.0])         # NED ↔ MuJoCo's world (north, west, up)
OPEN_ENVELOPE = {"NN_MAX_ATT_ERR": 180.0, "NN_MAX_RATE": 2000.0, "NN_MAX_POS_ERR": 1000.0, "PSC_ACCZ_MAX": 30.0}


def engage(sim: Simulation, controller: str) -> None:
    if controller == "raptor":
        sim.autopilot.params.set("NN_ENABLE", 1)


def flying(sim: Simulation, controller: str) -> bool:
    return sim.autopilot.controller == ("neural" if controller == "raptor" else "pid")


@dataclass
class Hover:
    rms_truth_m: float
    rms_est_m: float
    sink_m: float
    yaw_dev_deg: float
    flew: bool


def hover_trial(controller: str, state_source: str, seed: int, hold_s: float) -> Hover:
    with make_sim(seed=seed, state_source=state_source, policy=load_raptor()) as sim:
        ap = sim.autopilot
        fly_to_hover(sim, HOVER_M, settle_s=3.0)
        sp = ap._task_sp
        steps = round(1e6 / sim.dt_us)
        before = []
        for _ in range(round(PRE_S * steps)):
            sim.step()
            before.append(sim.truth.pos_ned_m[2])
        engage(sim, controller)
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
                     math.degrees(max(abs(wrap_pi(y - sp.yaw_rad)) for y in yaw)), flying(sim, controller))


@dataclass(frozen=True)
class Throw:
    roll_rad: float
    pitch_rad: float
    vel_ned_mps: np.ndarray
    rate_frd_radps: np.ndarray
    yaw_offset_rad: float = 0.0          # heading turned from the one held


def random_throw(rng: np.random.Generator) -> Throw:
    tilt, speed, rate = math.radians(THROW_TILT_DEG), THROW_SPEED_MPS, THROW_RATE_RADPS
    return Throw(rng.uniform(-tilt, tilt), rng.uniform(-tilt, tilt), rng.uniform(-speed, speed, 3),
                 rng.uniform(-rate, rate, 3), rng.uniform(-math.pi, math.pi))


def heading_kept(throw: Throw) -> Throw:
    return Throw(throw.roll_rad, throw.pitch_rad, throw.vel_ned_mps, throw.rate_frd_radps)


def thrown_attitude(throw: Throw, quat: np.ndarray) -> np.ndarray:
    """The throw's attitude from the present one: its roll and pitch, the heading turned by its offset."""
    return quat_from_euler(throw.roll_rad, throw.pitch_rad, quat_to_euler(quat)[2] + throw.yaw_offset_rad)


def tilt_deg(quat: np.ndarray) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, quat_to_dcm(quat)[2, 2]))))


class Hand:
    """A physical throw (a step hook): an external wrench on the airframe, in MuJoCo's ``xfrc_applied``,
    so that the IMU feels every bit of it and the estimator follows. For HAND_TILT_S it holds the vehicle
    where it is and turns it to the throw's attitude (stiff PD on attitude and position, the motors still
    running under the controller, which fights it), then for HAND_FLING_S it drives velocity and body rate
    to the throw's, and lets go. The state at release is the throw as flown (the controller's fight makes
    it differ a little from the one asked for)."""

    def __init__(self, sim: Simulation, throw: Throw):
        quad = sim.vehicle
        self.data = quad.data
        self.body = mujoco.mj_name2id(quad.model, mujoco.mjtObj.mjOBJ_BODY, "base")
        self.mass_kg = quad.params.mass_kg
        self.inertia = np.array(quad.params.body_inertia_kgm2)
        t = sim.truth
        self.hold_ned_m = t.pos_ned_m.copy()
        self.quat_sp = thrown_attitude(throw, t.quat)
        self.throw = throw
        self.t0_us = sim.t_us
        self.released: TruthState | None = None

    def __call__(self, sim: Simulation) -> None:
        if self.released is not None:
            return
        t, age_s = sim.truth, (sim.t_us - self.t0_us) * 1e-6
        if age_s < HAND_TILT_S:
            force = self.mass_kg * (HAND_POS_KP * (self.hold_ned_m - t.pos_ned_m) - HAND_POS_KD * t.vel_ned_mps)
            torque = self.inertia * (HAND_ATT_KP * np.array(attitude_error_rotvec(t.quat, self.quat_sp))
                                     - HAND_ATT_KD * t.rate_frd_radps)
        elif age_s < HAND_TILT_S + HAND_FLING_S:
            force = self.mass_kg * HAND_FLING_K * (self.throw.vel_ned_mps - t.vel_ned_mps)
            torque = self.inertia * HAND_FLING_K * (self.throw.rate_frd_radps - t.rate_frd_radps)
        else:
            self.data.xfrc_applied[self.body] = 0.0
            self.released = t
            return
        self.data.xfrc_applied[self.body, :3] = _NED_TO_MJ @ force
        self.data.xfrc_applied[self.body, 3:] = _NED_TO_MJ @ quat_to_dcm(t.quat) @ torque


def throw_trial(controller: str, seed: int, throw: Throw, state_source: str) -> tuple[str, TruthState]:
    """(outcome: "recovered" or why not, the state thrown) for one throw: on ground truth the MuJoCo state
    is set to the throw; on the estimate the :class:`Hand` throws it."""
    with make_sim(seed=seed, state_source=state_source, policy=load_raptor()) as sim:
        ap = sim.autopilot
        fly_to_hover(sim, HOVER_M, settle_s=1.0)
        engage(sim, controller)
        sim.run_for(THROW_LEAD_S)
        if controller == "raptor":
            for name, value in OPEN_ENVELOPE.items():
                ap.params.set(name, value)
        touched = False
        if state_source == "truth":
            t = sim.truth
            sim.vehicle.set_state(t.pos_ned_m, throw.vel_ned_mps, thrown_attitude(throw, t.quat),
                                  throw.rate_frd_radps)
            sim.truth = thrown = sim.vehicle.truth()
        else:
            hand = Hand(sim, throw)
            sim.step_hooks.append(hand)
            while hand.released is None:
                sim.step()
                touched = touched or sim.truth.on_ground
            thrown = hand.released
        for _ in range(round(RECOVER_S * 1e6 / sim.dt_us)):
            sim.step()
            touched = touched or sim.truth.on_ground
        t = sim.truth
        if touched:
            return "hit the ground", thrown
        if not flying(sim, controller):
            why = [e.text for e in ap.events.history if e.text.startswith("NN fallback: ")]
            return f"monitor: {' '.join(why[-1].split()[2:4]) if why else 'PID'}", thrown
        if tilt_deg(t.quat) >= LEVEL_DEG:
            return "not level", thrown
        if np.linalg.norm(t.vel_ned_mps) >= SPEED_MPS:
            return "too fast", thrown
        if np.linalg.norm(t.rate_frd_radps) >= RATE_RADPS:
            return "still turning", thrown
        return "recovered", thrown


def throw_rows(throws: list[Throw], state_source: str, label: str) -> None:
    for controller in CONTROLLERS:
        results = [throw_trial(controller, i, throw, state_source) for i, throw in enumerate(throws)]
        outcomes = Counter(outcome for outcome, _ in results)
        others = ", ".join(f"{why} {n}" for why, n in sorted(outcomes.items()) if why != "recovered")
        thrown = [t for _, t in results]
        print(f"  {label:24s} {controller:7s} recovered {outcomes['recovered']:3d} / {len(results)}"
              f"   thrown: tilt {np.mean([tilt_deg(t.quat) for t in thrown]):4.1f}° "
              f"|v| {np.mean([np.linalg.norm(t.vel_ned_mps) for t in thrown]):.2f} m/s "
              f"|ω| {np.mean([np.linalg.norm(t.rate_frd_radps) for t in thrown]):.2f} rad/s (means)"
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
        for controller in CONTROLLERS:
            runs = [hover_trial(controller, source, seed, args.hold) for seed in seeds]
            assert all(r.flew for r in runs), f"{controller} did not fly every {source} hover to the end"
            cols = []
            for key in ("rms_truth_m", "rms_est_m", "sink_m", "yaw_dev_deg"):
                v = np.array([getattr(r, key) for r in runs])
                cols.append(f"{v.mean():8.3f} ({v.max():6.3f})")
            print(f"  {source:6s} {controller:7s} " + " ".join(cols))
    rng = np.random.default_rng(2025)
    throws = [random_throw(rng) for _ in range(max(args.throws, args.hand_throws))]
    kept = [heading_kept(t) for t in throws]
    print(f"\nrandom throws (roll/pitch ±{THROW_TILT_DEG:g}°, ±{THROW_SPEED_MPS:g} m/s, ±{THROW_RATE_RADPS:g} rad/s "
          f"per axis), the same for both; recovered {RECOVER_S:g} s later: level < {LEVEL_DEG:g}°, "
          f"< {SPEED_MPS:g} m/s, < {RATE_RADPS:g} rad/s, no ground contact")
    throw_rows(kept[:args.throws], "truth", f"truth, set, {args.throws}")
    throw_rows(throws[:args.throws], "truth", f"truth, set, ±180° yaw, {args.throws}")
    throw_rows(kept[:args.hand_throws], "ekf", f"ekf, by hand, {args.hand_throws}")
    print(f"\n{time.perf_counter() - wall0:.0f} s wall")


if __name__ == "__main__":
    main()
