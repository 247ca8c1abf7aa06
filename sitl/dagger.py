"""Fly-and-collect for behaviour cloning: seeded GUIDED training flights, and the DAgger loop around
:mod:`flightstack.learning.bc`.

:func:`fly_training_flight` flies one seeded scenario in the full SITL (MuJoCo, sensors, the filter) and
logs it: take-off to 10 m in GUIDED, then :data:`LEGS_PER_FLIGHT` goto steps of random direction,
length (up to 6 m horizontally, 2 m vertically), speed (1–5 m/s) and heading (any; a policy-flown flight
turns by up to :data:`POLICY_YAW_STEP_RAD` a leg, as the safety monitor measures a position-span
policy's attitude from level at the setpoint heading and trips beyond 30°), each held for a random
3–6 s, then a landing. With a policy and ``controller="neural"`` the policy flies it (the safety
monitor hands back to PID on a problem; the driver asks for the policy again at the next leg), which is
how DAgger visits the policy's own states. :func:`dagger` alternates train → fly → relabel → aggregate.

Lives in ``sitl/`` because it drives the simulator; the learning itself (``flightstack/learning/bc.py``)
never imports ``sitl``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightstack.frames import quat_conjugate, quat_from_euler, quat_multiply, quat_to_euler
from flightstack.logs.flight_log import read_flight_log
from sitl.eval_scenarios import ControllerSpec, make_sim, take_off
from sitl.simulation import SimConfig, Simulation, WindConfig

LEGS_PER_FLIGHT = 6
POLICY_YAW_STEP_RAD = 0.4                # heading change per leg of a policy-flown flight (PID: any heading)


@dataclass(frozen=True)
class FlightReport:
    """What a flight measured: RMS distance (m) to the setpoint over the 2 s after the last leg, on the
    estimate and on ground truth; the fraction of airborne steps the policy flew; its ``NN fallback``
    events (the landing's switch to LAND, outside the default ``NN_IN_MODES``, is one)."""
    log_dir: Path
    hover_rms_est_m: float
    hover_rms_truth_m: float
    neural_fraction: float
    fallbacks: int


class NoisyAttitudeLoop:
    """The PID attitude loop with an Ornstein–Uhlenbeck disturbance (``sigma_radps`` stationary 1σ,
    ``tau_s`` correlation time) added to its rate setpoint: it pushes the PID off its own path (DART,
    Laskey et al. 2017) so the logs hold states around it, which :func:`~flightstack.learning.bc.relabel`
    labels with the clean PID's command."""

    name = "attitude_p_noisy"

    def __init__(self, pid, rng: np.random.Generator, sigma_radps: float, tau_s: float = 0.3):
        self.pid, self.rng, self.sigma, self.tau_s = pid, rng, sigma_radps, tau_s
        self.noise = np.zeros(3)

    def reset(self, state) -> None:
        self.pid.reset(state)
        self.noise[:] = 0.0

    def update(self, setpoint, state, dt_s: float):
        out = self.pid.update(setpoint, state, dt_s)
        if dt_s > 0:
            decay = math.exp(-dt_s / self.tau_s)
            self.noise = decay * self.noise + self.sigma * math.sqrt(1 - decay * decay) * self.rng.standard_normal(3)
        out.rate_frd_radps = out.rate_frd_radps + self.noise
        return out


def fly_training_flight(log_dir: Path, seed: int, policy_path: Path | None = None,
                        legs: int = LEGS_PER_FLIGHT, wind_max_mps: float = 2.0,
                        noise_radps: float = 0.0, attitude_steps: bool = False) -> FlightReport:
    """One seeded GUIDED flight logged to ``log_dir`` (a new folder); flown by the policy when given,
    else by PID, its rate setpoint disturbed by :class:`NoisyAttitudeLoop` when ``noise_radps`` > 0.
    ``attitude_steps``: each leg ends with a 0.8 s GUIDED attitude target (roll and pitch up to ±15°,
    hover thrust over the tilt), the excitation an attitude-span policy needs."""
    rng = np.random.default_rng(seed)
    wind = WindConfig(float(rng.uniform(0.0, wind_max_mps)), float(rng.uniform(0.0, 360.0)),
                      float(rng.uniform(0.0, 0.5 * wind_max_mps)))
    config = SimConfig(seed=seed, speedup=0, wind=wind, log_dir=log_dir, policy_path=policy_path,
                       controller="neural" if policy_path is not None else "pid")
    with Simulation(config) as sim:
        ap = sim.autopilot
        if noise_radps > 0:
            ap.replace_loop("attitude", NoisyAttitudeLoop(ap.pid_loops["attitude"], rng, noise_radps))
        ok = take_off(sim, settle_s=2.0)
        hover = ap.state.pos_ned_m.copy()
        for _ in range(legs if ok else 0):
            if policy_path is not None and ap.controller == "pid":
                ap.params.set("NN_ENABLE", 1, persist=False)           # ask again after a fallback
            dist_m = rng.uniform(0.0, 6.0)
            bearing = rng.uniform(-math.pi, math.pi)
            offset = np.array([dist_m * math.cos(bearing), dist_m * math.sin(bearing), rng.uniform(-2.0, 2.0)])
            speed_mps = float(rng.uniform(1.0, 5.0))
            if policy_path is None:
                yaw = rng.uniform(-math.pi, math.pi)
            else:        # the monitor trips a position-span policy beyond 30° from level at the setpoint heading
                yaw = quat_to_euler(ap.state.quat)[2] + rng.uniform(-POLICY_YAW_STEP_RAD, POLICY_YAW_STEP_RAD)
            ap.goto(hover + offset, speed_mps, float(yaw))
            sim.run_for(float(rng.uniform(3.0, 6.0)))
            if attitude_steps:
                _attitude_step(sim, *np.radians(rng.uniform(-15.0, 15.0, 2)), seconds=0.8)
                ap.goto(ap.state.pos_ned_m.copy(), 2.0)
                sim.run_for(1.5)
        target = ap.tasks[ap.mode].update(ap._context(), 0.0).pos_ned_m.copy() if ok else np.zeros(3)
        est, truth = [], []
        for _ in range(round(2.0 * 1e6 / sim.dt_us) if ok else 0):
            sampled = sim.truth.pos_ned_m.copy()
            sim.step()
            est.append(ap.state.pos_ned_m - target)
            truth.append(sampled - target)
        sim.land()
        sim.wait_until(lambda: not ap.armed, timeout_s=40.0)
    log = read_flight_log(log_dir)
    air = (log.column("armed") == 1) & (log.column("landed") == 0)
    neural = float(np.mean(log.column("controller")[air] == 1)) if air.any() else 0.0
    fallbacks = int(sum(t.startswith("NN fallback") for t in log.events.column("text").to_pylist()))
    return FlightReport(Path(log_dir), _rms_norm(est), _rms_norm(truth), neural, fallbacks)


def _rms_norm(vectors: list[np.ndarray]) -> float:
    return float(np.sqrt(np.mean(np.sum(np.square(vectors), axis=1)))) if len(vectors) else math.nan


@dataclass(frozen=True)
class Evaluation:
    """A fixed seeded check of one controller: 10 s GUIDED hover at 10 m (RMS distance to the setpoint,
    on the estimate and on truth), then a 5 m north step (overshoot, 90 % rise time, settling time to
    0.25 m, as tests/test_quad_flight.py measures PID), with the fraction of those steps the policy flew."""
    hover_rms_est_m: float
    hover_rms_truth_m: float
    step_overshoot: float
    step_rise_s: float
    step_settle_s: float
    neural_fraction: float

    def row(self) -> str:
        return (f"hover RMS est {self.hover_rms_est_m:.3f} m truth {self.hover_rms_truth_m:.3f} m | 5 m step: "
                f"overshoot {100 * self.step_overshoot:.1f} %, rise {self.step_rise_s:.2f} s, "
                f"settle {self.step_settle_s:.2f} s | neural {100 * self.neural_fraction:.0f} %")


def _flown_by(policy_path: Path | None) -> ControllerSpec:
    """The policy file from take-off, or PID when None."""
    return ControllerSpec("pid") if policy_path is None else ControllerSpec("policy", str(policy_path))


def evaluate(policy_path: Path | None, seed: int = 7, state_source: str = "ekf") -> Evaluation:
    """Fly :class:`Evaluation`'s check with PID (``policy_path`` None) or the policy (from take-off), on
    the filter's estimate or (``state_source="truth"``) on ground truth."""
    with make_sim(_flown_by(policy_path), seed, state_source=state_source) as sim:
        ap = sim.autopilot
        if not take_off(sim, settle_s=5.0):
            return Evaluation(*(math.nan,) * 5, 0.0)
        target = ap.tasks[ap.mode].update(ap._context(), 0.0).pos_ned_m.copy()
        est, truth, t_s, neural = [], [], [], []

        def record(seconds: float, goal: np.ndarray) -> None:
            for _ in range(round(seconds * 1e6 / sim.dt_us)):
                sampled = sim.truth.pos_ned_m.copy()
                t_s.append(sim.time_s)
                sim.step()
                est.append(ap.state.pos_ned_m - goal)
                truth.append(sampled - goal)
                neural.append(ap.controller == "neural")

        record(10.0, target)
        start = ap.state.pos_ned_m.copy()
        goal = start + np.array([5.0, 0.0, 0.0])
        ap.goto(goal)
        n0 = len(est)
        record(8.0, goal)
    err = np.array(est[n0:])
    progress = err[:, 0] + 5.0                       # metres travelled north
    t = np.array(t_s[n0:]) - t_s[n0]
    dist = np.linalg.norm(err, axis=1)
    outside = np.flatnonzero(dist > 0.25)
    if not len(outside):
        settle = 0.0
    else:
        settle = t[outside[-1] + 1] if outside[-1] + 1 < len(t) else math.nan      # nan: never settled
    risen = np.flatnonzero(progress >= 4.5)
    return Evaluation(_rms_norm(est[:n0]), _rms_norm(truth[:n0]), float((progress.max() - 5.0) / 5.0),
                      float(t[risen[0]]) if len(risen) else math.nan, float(settle), float(np.mean(neural)))


def _attitude_step(sim: Simulation, roll_rad: float, pitch_rad: float, seconds: float) -> list[float]:
    """Hold a GUIDED attitude target (at the current heading, refreshed every step like an offboard
    client) for ``seconds``; returns the attitude error angle (deg, truth against target) per step."""
    ap = sim.autopilot
    yaw = quat_to_euler(ap.state.quat)[2]
    q = quat_from_euler(roll_rad, pitch_rad, yaw)
    thrust = ap.hover.value / (math.cos(roll_rad) * math.cos(pitch_rad))
    err = []
    for _ in range(round(seconds * 1e6 / sim.dt_us)):
        ap.set_attitude_target(q, thrust)
        sim.step()
        dq = quat_multiply(quat_conjugate(q), sim.truth.quat)
        err.append(math.degrees(2 * math.acos(min(1.0, abs(float(dq[3]))))))
    return err


@dataclass(frozen=True)
class AttitudeStep:
    """The 10° roll step of tests/test_quad_flight.py (1 s, GUIDED attitude target): RMS attitude error
    over the second (deg, truth against the target), 90 % rise time, overshoot; neural share of it."""
    rms_error_deg: float
    rise_s: float
    overshoot: float
    neural_fraction: float

    def row(self) -> str:
        return (f"10 deg roll step: RMS error {self.rms_error_deg:.2f} deg, rise {self.rise_s:.3f} s, "
                f"overshoot {100 * self.overshoot:.1f} % | neural {100 * self.neural_fraction:.0f} %")


def evaluate_attitude_step(policy_path: Path | None, seed: int = 5) -> AttitudeStep:
    """Fly the 10° roll step with PID (``policy_path`` None) or an attitude-span policy flying from take-off."""
    with make_sim(_flown_by(policy_path), seed) as sim:
        ap = sim.autopilot
        if not take_off(sim, settle_s=5.0):
            return AttitudeStep(math.nan, math.nan, math.nan, 0.0)
        neural, roll = [], []
        sim.step_hooks.append(lambda s: (neural.append(ap.controller == "neural"),
                                         roll.append(math.degrees(quat_to_euler(s.truth.quat)[0]))))
        err = _attitude_step(sim, math.radians(10.0), 0.0, 1.0)
    roll_deg = np.array(roll)
    t = (np.arange(len(roll_deg)) + 1) * 2.5e-3
    risen = np.flatnonzero(roll_deg >= 9.0)
    return AttitudeStep(float(np.sqrt(np.mean(np.square(err)))), float(t[risen[0]]) if len(risen) else math.nan,
                        float((roll_deg.max() - 10.0) / 10.0), float(np.mean(neural)))


@dataclass(frozen=True)
class DaggerRound:
    round: int
    policy: Path
    samples: int
    policy_flown_samples: int
    val_loss: float
    flights: list[FlightReport]
    evaluation: Evaluation | None

    def row(self) -> str:
        fl = self.flights
        flown = (f" | its flights: hover RMS est {np.mean([f.hover_rms_est_m for f in fl]):.3f} m, neural "
                 f"{100 * np.mean([f.neural_fraction for f in fl]):.0f} %, fallbacks {sum(f.fallbacks for f in fl)}"
                 if fl else "")
        ev = f" | eval: {self.evaluation.row()}" if self.evaluation else ""
        return (f"round {self.round}: {self.samples} samples ({self.policy_flown_samples} policy-flown), "
                f"val loss {self.val_loss:.4f}{flown}{ev}")


#: rate-setpoint disturbance (rad/s, 1σ) of the PID corpus flights, cycled: clean, mild, strong
CORPUS_NOISE_RADPS = (0.0, 0.4, 1.0)


@dataclass(frozen=True)
class TrainingFlight:
    """One flight of the corpus or a DAgger round, a job for :func:`fly_job`."""
    log_dir: Path
    seed: int
    policy_path: Path | None = None
    legs: int = LEGS_PER_FLIGHT
    noise_radps: float = 0.0


def fly_job(flight: TrainingFlight) -> FlightReport:
    return fly_training_flight(flight.log_dir, flight.seed, flight.policy_path, legs=flight.legs,
                               noise_radps=flight.noise_radps)


def fly_corpus(out_dir: Path, seed: int, flights: int, workers: int = 1, ray_address: str | None = None) -> list[Path]:
    """``flights`` seeded PID training flights, their rate setpoints disturbed as :data:`CORPUS_NOISE_RADPS`
    (through :func:`flightstack.runs.parallel.run_many`: ``workers`` processes or the Ray cluster at
    ``ray_address``)."""
    from flightstack.runs.parallel import run_many
    jobs = [TrainingFlight(Path(out_dir).resolve() / f"pid_{k:03d}", seed * 10_000 + 5_000 + k, legs=8,
                           noise_radps=CORPUS_NOISE_RADPS[k % len(CORPUS_NOISE_RADPS)]) for k in range(flights)]
    run_many(fly_job, jobs, workers, ray_address)
    return [Path(out_dir) / job.log_dir.name for job in jobs]


def dagger(config: dict, out_dir: Path, seed: int, rounds: int = 3, flights_per_round: int = 6,
           evaluate_each: bool = True, retrain_epochs: int | None = None,
           corpus_flights: int = 36, workers: int = 1, ray_address: str | None = None) -> list[DaggerRound]:
    """Behaviour cloning (round 0) on the config's logs, or without any on ``corpus_flights`` PID flights
    flown first (:func:`fly_corpus`), then ``rounds`` × (fly the latest policy on ``flights_per_round``
    new seeded flights → relabel those logs with the PID → aggregate → retrain, warm-started from the
    latest policy). The flights of the corpus and of each round run through
    :func:`flightstack.runs.parallel.run_many` (``workers`` processes, or the Ray cluster at ``ray_address``)."""
    from flightstack.learning import bc
    from flightstack.runs.parallel import run_many

    out_dir = Path(out_dir)
    span = bc.span_from_name(config.get("span", "position..rate"))
    stride = int(config.get("stride", 4))
    if not config.get("logs") and not config.get("dataset"):
        config = {**config, "logs": [str(p) for p in fly_corpus(out_dir / "corpus", seed, corpus_flights, workers,
                                                                ray_address)]}
    extra = {**bc.augmentation(config), "val_fraction": float(config.get("val_fraction", 0.15))}
    parts = [bc.demonstrations([f], span, True, stride, seed=seed + k, **extra)
             for k, f in enumerate(bc.load_flights(config))]
    sources = list(config.get("logs", [])) + ([config["dataset"]] if isinstance(config.get("dataset"), str)
                                              else list(config.get("dataset", [])))
    history: list[DaggerRound] = []
    policy: Path | None = None
    for r in range(rounds + 1):
        flown: list[FlightReport] = []
        if policy is not None:
            jobs = [TrainingFlight(out_dir.resolve() / f"round_{r}" / f"flight_{k}", seed * 10_000 + r * 100 + k,
                                   Path(policy).resolve()) for k in range(flights_per_round)]
            flown = run_many(fly_job, jobs, workers, ray_address)
            for job in jobs:
                log_dir = out_dir / f"round_{r}" / job.log_dir.name
                parts.append(bc.demonstrations([bc.flight_from_log(log_dir)], span, True, stride, seed=job.seed,
                                               **extra))
                sources.append(str(log_dir))
        round_config = {**config, "logs": list(sources)}         # what the fit learnt from (provenance)
        if policy is not None:
            round_config["warm_start"] = str(policy)
            if retrain_epochs is not None:
                round_config["epochs"] = retrain_epochs
        fit = bc.fit_bc(round_config, out_dir / f"round_{r}", seed, demos=bc.Demonstrations.concat(parts))
        policy = fit.path
        ev = evaluate(policy) if evaluate_each else None
        demos = bc.Demonstrations.concat(parts)
        history.append(DaggerRound(r, policy, fit.samples, int(demos.policy_flown.sum()), fit.val_loss, flown, ev))
        print(history[-1].row(), flush=True)
    (out_dir / "dagger.json").write_text(json.dumps([
        {"round": h.round, "policy": str(h.policy), "samples": h.samples, "val_loss": h.val_loss,
         "policy_flown_samples": h.policy_flown_samples,
         "flights": [{"hover_rms_est_m": f.hover_rms_est_m, "hover_rms_truth_m": f.hover_rms_truth_m,
                      "neural_fraction": f.neural_fraction, "fallbacks": f.fallbacks} for f in h.flights],
         "evaluation": h.evaluation.__dict__ if h.evaluation else None} for h in history], indent=1))
    return history


def main(argv: list[str] | None = None) -> int:
    """``python -m sitl.dagger CONFIG.toml --out DIR [--seed N] [--rounds R] [--flights F]``"""
    import argparse
    import tomllib

    parser = argparse.ArgumentParser(prog="python -m sitl.dagger", description=__doc__.splitlines()[0])
    parser.add_argument("config", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--flights", type=int, default=6)
    parser.add_argument("--retrain-epochs", type=int, default=None)
    parser.add_argument("--corpus-flights", type=int, default=36, help="PID flights flown first when the "
                        "config names no logs")
    parser.add_argument("--workers", type=int, default=1, help="flights run in parallel processes")
    parser.add_argument("--ray", default=None, metavar="ADDRESS", help="run the flights on a Ray cluster")
    args = parser.parse_args(argv)
    config = tomllib.loads(args.config.read_text())
    t0 = time.perf_counter()
    print(f"PID: {evaluate(None).row()}", flush=True)
    dagger(config, args.out, args.seed, args.rounds, args.flights, retrain_epochs=args.retrain_epochs,
           corpus_flights=args.corpus_flights, workers=args.workers, ray_address=args.ray)
    print(f"wall time {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
