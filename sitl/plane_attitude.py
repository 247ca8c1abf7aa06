"""The fixed wing's attitude scenarios in the full SITL (JSBSim, sensors, the filter): seeded training
flights for the ``attitude..surfaces`` policy, and the roll-step, pitch-step and circuit evaluation of
PID against a policy.

Every scenario takes off with PID in TAKEOFF mode to :data:`CLIMB_HEIGHT_M` and settles in the loiter it
ends in; the trim pitch and throttle are read there. Steps and excitation are flown in FBWA, the pilot's
sticks (refreshed every step, as a ground station's MANUAL_CONTROL stream) being the roll and pitch
setpoints. A policy is loaded in shadow from the start and engaged (``NN_ENABLE`` 1) where the scenario
says, so the PID and the policy runs of one seed share everything before it, bit for bit.

* :func:`fly_excitation` — random FBWA segments (bank ±40°, pitch −10 … +12° about trim, throttle,
  1–4 s each), kept above :data:`FLOOR_M` and above stall, in a random wind: the corpus's states.
* :func:`fly_circuit` — :func:`sitl.demo.circuit_mission` in AUTO, take-off to landing, in a random wind.
* :func:`attitude_step` — 3 s level, then a 10° roll (or pitch) step held 3 s: RMS error (truth against
  the setpoint) over the step, 90 % rise time, overshoot.

Lives in ``sitl/`` because it drives the simulator; the learning (:mod:`flightstack.learning.plane_bc`)
never imports ``sitl``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from flightstack.frames import quat_to_euler
from flightstack.navigation.mission import MissionType
from flightstack.pilot_input import PilotInput
from flightstack.policy.policy_file import load_policy
from sitl.demo import circuit_mission
from sitl.simulation import SimConfig, Simulation, WindConfig

CLIMB_HEIGHT_M = 80.0
FLOOR_M = 40.0                 # excitation: below this height above home, climb at trim + 8°
STALL_MARGIN_MPS = 14.0        # excitation: below this airspeed, pitch trim − 4° at full throttle
STEP_DEG = 10.0
LEVEL_S, STEP_S = 3.0, 3.0


def make_plane_sim(seed: int, policy_path: Path | None = None, wind: WindConfig | None = None,
                   log_dir: Path | None = None) -> Simulation:
    """The plane SITL on the estimate, a policy (if any) loaded in shadow."""
    policy = load_policy(policy_path, vehicle="plane") if policy_path is not None else None
    return Simulation(SimConfig(vehicle="plane", seed=seed, speedup=0, wind=wind or WindConfig(),
                                log_dir=log_dir, policy=policy))


def engage(sim: Simulation, on: bool = True) -> None:
    if sim.autopilot.nn is not None:
        sim.autopilot.params.set("NN_ENABLE", 1 if on else 0, persist=False)


def climb_out(sim: Simulation, height_m: float = CLIMB_HEIGHT_M, settle_s: float = 8.0) -> tuple[float, float]:
    """Arm, TAKEOFF to ``height_m``, settle ``settle_s`` in its loiter; returns the mean (pitch, throttle)
    setpoints of the settled second, the trim. Raises RuntimeError if the plane does not get there."""
    ap = sim.autopilot
    if not sim.wait_until(lambda: ap.estimator.converged and not ap.prearm_failures(), timeout_s=30.0):
        raise RuntimeError("estimator not ready")
    ap.params.set("TKOFF_ALT", height_m, persist=False)
    if not (sim.arm().ok and sim.set_mode("TAKEOFF").ok):
        raise RuntimeError("take-off refused")
    if not sim.wait_until(lambda: -(ap.state.pos_ned_m[2] - ap.home_ned_m[2]) > height_m - 3.0, timeout_s=120.0):
        raise RuntimeError("take-off did not reach its height")
    sim.run_for(settle_s - 1.0)
    trim = []
    for _ in range(round(1e6 / sim.dt_us)):
        sim.step()
        trim.append((ap.trace[1], ap.trace[2]))
    pitch, throttle = np.mean(trim, axis=0)
    return float(pitch), float(throttle)


def fbwa_sticks(sim: Simulation, roll_rad: float, pitch_rad: float, throttle: float) -> PilotInput:
    """The FBWA sticks asking for that bank, pitch and throttle."""
    p = sim.autopilot.params
    pitch_limit_cd = p["LIM_PITCH_MAX"] if pitch_rad >= 0 else -p["LIM_PITCH_MIN"]
    return PilotInput(sim.t_us, roll=math.degrees(roll_rad) * 100.0 / p["LIM_ROLL_CD"],
                      pitch=-math.degrees(pitch_rad) * 100.0 / pitch_limit_cd, throttle=throttle)


def hold_fbwa(sim: Simulation, roll_rad: float, pitch_rad: float, throttle: float, seconds: float,
              record: list | None = None) -> None:
    """Fly FBWA on those setpoints for ``seconds``; ``record`` gets (roll, pitch truth; roll, pitch
    setpoint; the policy's surfaces applied) per step."""
    ap = sim.autopilot
    for _ in range(round(seconds * 1e6 / sim.dt_us)):
        ap.set_pilot_input(fbwa_sticks(sim, roll_rad, pitch_rad, throttle))
        sim.step()
        if record is not None:
            roll, pitch, _ = quat_to_euler(sim.truth.quat)
            record.append((roll, pitch, ap.trace[0], ap.trace[1], policy_applied(sim)))


def policy_applied(sim: Simulation) -> bool:
    """A policy flies and the surfaces sent are its action."""
    ap = sim.autopilot
    return ap.controller == "neural" and bool(np.all(ap.trace[10:13] == np.clip(ap.nn.action, -1.0, 1.0)))


def _random_wind(rng: np.random.Generator, max_mps: float) -> WindConfig:
    return WindConfig(float(rng.uniform(0.0, max_mps)), float(rng.uniform(0.0, 360.0)),
                      float(rng.uniform(0.0, 0.3 * max_mps)))


def fly_excitation(log_dir: Path, seed: int, policy_path: Path | None = None, seconds: float = 90.0,
                   wind_max_mps: float = 5.0) -> Path:
    """One logged excitation flight (see the module docstring); a policy, when given, flies the FBWA part
    (asked again after a fallback). Returns the log folder."""
    rng = np.random.default_rng(seed)
    with make_plane_sim(seed, policy_path, _random_wind(rng, wind_max_mps), log_dir) as sim:
        ap = sim.autopilot
        trim_pitch, trim_throttle = climb_out(sim)
        sim.set_mode("FBWA")
        t_end = sim.time_s + seconds
        while sim.time_s < t_end and ap.armed:
            engage(sim, policy_path is not None)
            height = -(ap.state.pos_ned_m[2] - ap.home_ned_m[2])
            roll = math.radians(rng.uniform(-40.0, 40.0))
            pitch = trim_pitch + math.radians(rng.uniform(-10.0, 12.0))
            throttle = float(np.clip(trim_throttle + rng.uniform(-0.3, 0.4), 0.0, 1.0))
            if height < FLOOR_M:
                roll, pitch, throttle = 0.5 * roll, trim_pitch + math.radians(8.0), 1.0
            elif ap.state.airspeed_mps < STALL_MARGIN_MPS:
                pitch, throttle = trim_pitch - math.radians(4.0), 1.0
            hold_fbwa(sim, roll, pitch, throttle, float(rng.uniform(1.0, 4.0)))
    return Path(log_dir)


def fly_circuit(log_dir: Path | None, seed: int, policy_path: Path | None = None, wind_max_mps: float = 4.0,
                wind: WindConfig | None = None, record: list | None = None) -> bool:
    """The demo circuit in AUTO, logged; a policy, when given, flies it from boot (the ground phases are
    PID's). ``record`` gets (roll, pitch truth; setpoints; neural; airborne) per step. True when it landed
    and disarmed."""
    rng = np.random.default_rng(seed)
    wind = wind or _random_wind(rng, wind_max_mps)
    with make_plane_sim(seed, policy_path, wind, log_dir) as sim:
        ap = sim.autopilot
        engage(sim, policy_path is not None)
        if not sim.wait_until(lambda: ap.estimator.converged and not ap.prearm_failures(), timeout_s=30.0):
            return False
        ap.missions.replace(MissionType.MISSION, circuit_mission(sim.config.home, sim.config.heading_deg))
        if not (sim.arm().ok and ap.mission_start().ok):
            return False
        if record is not None:
            sim.step_hooks.append(lambda s: record.append(
                (*quat_to_euler(s.truth.quat)[:2], ap.trace[0], ap.trace[1], policy_applied(s),
                 ap.armed and not ap.landed and not ap.demand.ground)))
        landed = sim.wait_until(lambda: not ap.armed, timeout_s=300.0)
    return landed


@dataclass(frozen=True)
class StepResult:
    """One step: RMS error over the step (deg, truth against the setpoint), 90 % rise time (s),
    overshoot (fraction of the step), the share of its steps whose surfaces were the policy's."""
    axis: str
    rms_error_deg: float
    rise_s: float
    overshoot: float
    neural_fraction: float


def attitude_step(seed: int, axis: str = "roll", policy_path: Path | None = None,
                  wind: WindConfig | None = None) -> StepResult:
    """The 10° ``axis`` ("roll" or "pitch") step in FBWA after a PID climb-out; a policy engages at the
    start of the level segment."""
    with make_plane_sim(seed, policy_path, wind) as sim:
        trim_pitch, trim_throttle = climb_out(sim)
        sim.set_mode("FBWA")
        engage(sim, policy_path is not None)
        hold_fbwa(sim, 0.0, trim_pitch, trim_throttle, LEVEL_S)
        step = math.radians(STEP_DEG)
        rows: list = []
        if axis == "roll":
            hold_fbwa(sim, step, trim_pitch, trim_throttle, STEP_S, rows)
        else:
            hold_fbwa(sim, 0.0, trim_pitch + step, trim_throttle, STEP_S, rows)
    r = np.array(rows, float)
    i = 0 if axis == "roll" else 1
    err = np.degrees(r[:, 2 + i] - r[:, i])
    start = trim_pitch if axis == "pitch" else 0.0
    progress = (r[:, i] - start) / step
    t = (np.arange(len(r)) + 1) * sim.dt_us * 1e-6
    risen = np.flatnonzero(progress >= 0.9)
    return StepResult(axis, float(np.sqrt(np.mean(err ** 2))), float(t[risen[0]]) if len(risen) else math.nan,
                      float(progress.max() - 1.0), float(np.mean(r[:, 4])))


@dataclass(frozen=True)
class CircuitResult:
    """The circuit: RMS roll and pitch error (deg, truth against the setpoints) while airborne, whether it
    landed and disarmed, the share of the airborne steps the policy flew."""
    roll_rms_deg: float
    pitch_rms_deg: float
    landed: bool
    neural_fraction: float


def evaluate_circuit(seed: int, policy_path: Path | None = None, wind: WindConfig | None = None) -> CircuitResult:
    rows: list = []
    landed = fly_circuit(None, seed, policy_path, wind=wind or WindConfig(), record=rows)
    r = np.array(rows, float)
    air = r[:, 5] > 0.5
    err = np.degrees(r[air, 2:4] - r[air, 0:2])
    return CircuitResult(*(float(v) for v in np.sqrt(np.mean(err ** 2, axis=0))), landed, float(np.mean(r[air, 4])))


@dataclass(frozen=True)
class PlaneFlight:
    """One logged corpus flight, a job for :func:`fly_logged`: ``kind`` "excitation" or "circuit"."""
    kind: str
    folder: Path
    seed: int
    policy_path: Path | None = None


def fly_logged(flight: PlaneFlight) -> Path:
    if flight.kind == "excitation":
        return fly_excitation(flight.folder, flight.seed, flight.policy_path)
    fly_circuit(flight.folder, flight.seed, flight.policy_path)
    return flight.folder


def fly_corpus(out_dir: Path, seed: int, excitation: int = 6, circuits: int = 3,
               policy_path: Path | None = None, workers: int = 1, ray_address: str | None = None) -> list[Path]:
    """``excitation`` excitation flights and ``circuits`` circuits, seeds ``seed``, ``seed + 1``, …, logged
    under ``out_dir`` (one folder each); flown by the policy when given (DAgger). The flights run through
    :func:`flightstack.runs.parallel.run_many` (``workers`` processes, or the Ray cluster at ``ray_address``)."""
    from flightstack.runs.parallel import run_many
    out_dir = Path(out_dir).resolve()
    tag = "policy" if policy_path is not None else "pid"
    policy_path = Path(policy_path).resolve() if policy_path is not None else None
    flights = [PlaneFlight("excitation", out_dir / f"excitation-{tag}-seed{seed + k}", seed + k, policy_path)
               for k in range(excitation)]
    flights += [PlaneFlight("circuit", out_dir / f"circuit-{tag}-seed{seed + k}", seed + k, policy_path)
                for k in range(excitation, excitation + circuits)]
    return run_many(fly_logged, flights, workers, ray_address)


def dagger(config: dict, out_dir: Path, seed: int, corpus: Sequence[Path], rounds: int = 2,
           excitation: int = 3, circuits: int = 1, workers: int = 1, ray_address: str | None = None) -> Path:
    """DAgger around :func:`~flightstack.learning.plane_bc.fit_plane_bc`: fit on ``corpus``, then
    ``rounds`` times fly the policy (``excitation`` + ``circuits`` flights), relabel everything flown so far
    and fit again. Returns the last policy file; each round's is ``out_dir/round<k>/policy.pt``."""
    from flightstack.learning.bc import flight_from_log
    from flightstack.learning.plane_bc import fit_plane_bc
    out_dir = Path(out_dir)
    folders = list(corpus)
    fit = fit_plane_bc(config, out_dir / "round0", seed, [flight_from_log(f) for f in folders])
    print(f"round 0: {len(folders)} flights, val loss {fit.val_loss:.4f}, {fit.seconds:.1f} s", flush=True)
    for k in range(1, rounds + 1):
        folders += fly_corpus(out_dir / "flights", seed + 1000 * k, excitation, circuits, fit.path, workers,
                              ray_address)
        fit = fit_plane_bc(config, out_dir / f"round{k}", seed, [flight_from_log(f) for f in folders])
        print(f"round {k}: {len(folders)} flights, val loss {fit.val_loss:.4f}, {fit.seconds:.1f} s", flush=True)
    return fit.path


def compared_flight(job: tuple[str, int, Path | None]) -> StepResult | CircuitResult:
    """One flight of :func:`comparison`: ("roll" | "pitch" | "circuit", seed, policy or None for PID)."""
    what, seed, policy_path = job
    return evaluate_circuit(seed, policy_path) if what == "circuit" else attitude_step(seed, what, policy_path)


def comparison(policy_path: Path, seed: int, workers: int = 1, ray_address: str | None = None) -> list[str]:
    """The evaluation table, PID against the policy: the roll and pitch steps and the circuit (its six
    flights through :func:`flightstack.runs.parallel.run_many`)."""
    from flightstack.runs.parallel import run_many
    policy_path = Path(policy_path).resolve()
    jobs = [(what, seed, p) for what in ("roll", "pitch", "circuit") for p in (None, policy_path)]
    flown = dict(zip(((what, p) for what, _, p in jobs), run_many(compared_flight, jobs, workers, ray_address)))
    lines = [f"{'scenario':<26}{'PID':>12}{'policy':>12}{'policy/PID':>12}  neural share"]
    for axis in ("roll", "pitch"):
        pid, nn = flown[axis, None], flown[axis, policy_path]
        lines.append(f"{'10 deg ' + axis + ' step RMS (deg)':<26}{pid.rms_error_deg:>12.3f}{nn.rms_error_deg:>12.3f}"
                     f"{nn.rms_error_deg / pid.rms_error_deg:>12.3f}  {100 * nn.neural_fraction:.0f} %")
        lines.append(f"{'  rise 90 % (s)':<26}{pid.rise_s:>12.3f}{nn.rise_s:>12.3f}")
        lines.append(f"{'  overshoot (%)':<26}{100 * pid.overshoot:>12.1f}{100 * nn.overshoot:>12.1f}")
    pid, nn = flown["circuit", None], flown["circuit", policy_path]
    for name, a, b in (("circuit roll RMS (deg)", pid.roll_rms_deg, nn.roll_rms_deg),
                       ("circuit pitch RMS (deg)", pid.pitch_rms_deg, nn.pitch_rms_deg)):
        lines.append(f"{name:<26}{a:>12.3f}{b:>12.3f}{b / a:>12.3f}  {100 * nn.neural_fraction:.0f} %")
    lines.append(f"{'circuit landed':<26}{str(pid.landed):>12}{str(nn.landed):>12}")
    return lines


def main(argv: list[str] | None = None) -> int:
    """``python -m sitl.plane_attitude corpus OUT | dagger CONFIG OUT | evaluate POLICY``, each with
    ``[--workers N | --ray ADDRESS]``."""
    import argparse
    import time

    parser = argparse.ArgumentParser(prog="python -m sitl.plane_attitude", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("corpus", help="fly and log the PID training corpus")
    c.add_argument("out", type=Path)
    c.add_argument("--seed", type=int, default=100)
    c.add_argument("--excitation", type=int, default=6)
    c.add_argument("--circuits", type=int, default=3)
    d = sub.add_parser("dagger", help="BC on the corpus, then DAgger rounds flying the policy")
    d.add_argument("config", type=Path)
    d.add_argument("out", type=Path)
    d.add_argument("--corpus", type=Path, required=True, help="folder of PID flight logs")
    d.add_argument("--rounds", type=int, default=2)
    d.add_argument("--seed", type=int, default=0)
    e = sub.add_parser("evaluate", help="roll step, pitch step and circuit: PID against the policy")
    e.add_argument("policy", type=Path)
    e.add_argument("--seed", type=int, default=1)
    for command in (c, d, e):
        command.add_argument("--workers", type=int, default=1, help="flights run in parallel processes")
        command.add_argument("--ray", default=None, metavar="ADDRESS", help="run the flights on a Ray cluster")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    if args.command == "corpus":
        folders = fly_corpus(args.out, args.seed, args.excitation, args.circuits, None, args.workers, args.ray)
        print(f"{len(folders)} flights under {args.out}")
    elif args.command == "dagger":
        from flightstack.learning.train import load_config
        policy = dagger(load_config(args.config), args.out, args.seed, sorted(args.corpus.iterdir()), args.rounds,
                        workers=args.workers, ray_address=args.ray)
        print(f"wrote {policy}")
    else:
        print("\n".join(comparison(args.policy, args.seed, args.workers, args.ray)))
    print(f"wall time {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
