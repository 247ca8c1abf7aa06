"""The training corpus: the PID stack flown on its own estimate through varied, seeded scenarios, one log
folder per flight.

Each flight is a full :class:`~sitl.simulation.Simulation` (MuJoCo, sensors, EKF, ``speedup=0``) that
waits for the filter, takes off in GUIDED to a drawn height and then flies one manoeuvre until
``duration_s`` of sim time:

* ``sysid``: the identification manoeuvre of :mod:`sitl.excitation` (steps with yaw turns and climbs,
  then rolling/pitching while yawing with varying thrust) from ``SYSID_HEIGHT_M``, in still air, with no
  throw or payload: the flights ``flightstack sysid`` identifies the vehicle from. Every
  ``SYSID_EVERY``-th flight is one, starting with the first (flight 0, 4, 8, ...), whatever the seed. It
  flies the whole manoeuvre even when that takes longer than ``duration_s`` (about 30 s of sim time);
* ``steps``: position steps of random size (0.5–4 m horizontally, up to ±1 m vertically) and direction,
  each held 2–4 s;
* ``circuit``: a 3–5 waypoint polygon of radius 2–5 m around the takeoff point, a leg every 2.5–4 s.

The other flights draw ``steps`` or ``circuit`` and, on top, each drawn independently from the flight's
seed:

* ``wind``: steady wind of 0–6 m/s from any direction with gusts of 0–2 m/s (1σ);
* ``throws``: 1–2 physical throws: a wrench applied to the vehicle's body for ``THROW_S`` through MuJoCo's
  ``data.xfrc_applied`` (world frame, at the centre of mass), sized for a velocity change of 1–2 m/s
  and a body-rate change of 1.75–3.5 rad/s in random directions. MuJoCo integrates it like any other
  force, so the IMU and the filter feel it (a teleport would leave the filter's attitude behind);
* ``payload``: a payload of 10–30 % of the vehicle's mass picked up mid-flight by adding it to the
  body's mass, ``model.body_mass[base] += payload_kg``: MuJoCo recomputes the composite inertia from
  ``body_mass`` every step, so gravity and the body's inertia to forces change at once (the payload is
  put at the body's centre of mass: its own moment of inertia is neglected). The autopilot is not told; its
  hover-thrust learning and integrators take it up, which is what the logs are for.

Everything is applied from outside the simulator, through ``sim.vehicle.model`` / ``sim.vehicle.data``
and ``sim.step_hooks``. Each throw and the payload is also logged as it happens, as a ``Disturbance:``
event in the flight log's events (:mod:`flightstack.logs.disturbances`: a throw with its span, the
payload as lasting), and the wind is in the log's run metadata, so the logs alone say which spans the
rigid-body physics does not explain. ``corpus.json`` in ``out_dir`` lists each flight's folder, seed and
scenario (event times in sim seconds). MuJoCo and the simulator are imported inside the functions, so
the CLI registers ``corpus`` without loading them.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from flightstack.logs.disturbances import SEVERITY, payload_text, throw_text

CORPUS_FILE = "corpus.json"
BASE_BODY = "base"                 # the Hummingbird MJCF's free body (models/hummingbird/hummingbird.xml)
THROW_S = 0.05                     # how long a throw's wrench is applied
MAX_THROW_DV_MPS = 2.0             # norms; the throws are up to 2 m/s and 2 rad/s per axis (3.5 rad/s)
MAX_THROW_DW_RADPS = 3.5
EVENTS_FROM_S = 6.5                # throws and payload wait for the climb (≤ 6 m at ~1.5 m/s after ~2.2 s of alignment)
CONVERGE_TIMEOUT_S = 15.0
MANOEUVRES = ("steps", "circuit")  # what the other flights draw from
SYSID = "sysid"
SYSID_EVERY = 4                    # flights 0, 4, 8, ... are identification flights
SYSID_HEIGHT_M = 5.0               # the manoeuvre's lowest step is 1.5 m below it
SYSID_CLIMB_TIMEOUT_S = 10.0
SYSID_SETTLE_S = 0.5


@dataclass
class Throw:
    t_s: float                     # sim time the wrench starts
    force_ned_n: list[float]
    torque_frd_nm: list[float]     # applied in the body axes the vehicle had when the throw started


@dataclass
class Scenario:
    manoeuvre: str
    height_m: float
    targets_ned_m: list[list[float]]     # relative to the takeoff point, flown in turn
    hold_s: list[float]                  # how long each target is held
    wind_mps: float = 0.0
    wind_from_deg: float = 0.0
    gust_mps: float = 0.0
    throws: list[Throw] = field(default_factory=list)
    payload_kg: float = 0.0
    payload_t_s: float | None = None


def draw_scenario(rng: np.random.Generator, duration_s: float, mass_kg: float, inertia_kgm2: np.ndarray) -> Scenario:
    """A random scenario for one flight of ``duration_s`` sim seconds. Throws fall between ``EVENTS_FROM_S``
    and 95 % of the flight, the payload in the first half of that window (so that its effect is logged)."""
    manoeuvre = MANOEUVRES[int(rng.integers(len(MANOEUVRES)))]
    height_m = float(rng.uniform(3.0, 6.0))
    targets, holds = [], []
    if manoeuvre == "steps":
        for _ in range(8):
            bearing = rng.uniform(0.0, 2.0 * math.pi)
            size = rng.uniform(0.5, 4.0)
            targets.append([size * math.cos(bearing), size * math.sin(bearing), float(rng.uniform(-1.0, 1.0))])
            holds.append(float(rng.uniform(2.0, 4.0)))
    else:
        corners = int(rng.integers(3, 6))
        radius = rng.uniform(2.0, 5.0)
        start = rng.uniform(0.0, 2.0 * math.pi)
        leg_s = float(rng.uniform(2.5, 4.0))
        for k in range(2 * corners):                     # twice round, the flight's end cuts it short
            a = start + 2.0 * math.pi * k / corners
            targets.append([radius * math.cos(a), radius * math.sin(a), 0.0])
            holds.append(leg_s)
    s = Scenario(manoeuvre, height_m, targets, holds)
    if rng.random() < 0.5:
        s.wind_mps, s.wind_from_deg, s.gust_mps = (float(rng.uniform(0.0, 6.0)), float(rng.uniform(0.0, 360.0)),
                                                   float(rng.uniform(0.0, 2.0)))
    window = (max(EVENTS_FROM_S, 0.45 * duration_s), 0.95 * duration_s)
    if window[1] <= window[0]:
        return s
    if rng.random() < 0.6:
        for t_s in np.sort(rng.uniform(*window, size=int(rng.integers(1, 3)))):
            dv = _random_vector(rng, MAX_THROW_DV_MPS)
            dw = _random_vector(rng, MAX_THROW_DW_RADPS)
            s.throws.append(Throw(float(t_s), (mass_kg * dv / THROW_S).tolist(),
                                  (inertia_kgm2 * dw / THROW_S).tolist()))
    if rng.random() < 0.5:
        s.payload_kg = float(rng.uniform(0.1, 0.3) * mass_kg)
        s.payload_t_s = float(rng.uniform(window[0], 0.5 * (window[0] + window[1])))
    return s


def sysid_scenario() -> Scenario:
    """An identification flight: the :mod:`sitl.excitation` manoeuvre in still air, undisturbed."""
    return Scenario(SYSID, SYSID_HEIGHT_M, [], [])


def _random_vector(rng: np.random.Generator, max_norm: float) -> np.ndarray:
    """A vector of uniformly random direction and a norm between half and all of ``max_norm``."""
    v = rng.normal(size=3)
    return v / np.linalg.norm(v) * rng.uniform(0.5 * max_norm, max_norm)


class Disturbances:
    """A step hook applying a scenario's throws and payload at their sim times."""

    def __init__(self, sim, scenario: Scenario):
        import mujoco
        self.model, self.data = sim.vehicle.model, sim.vehicle.data
        self.mass_kg, self.inertia_kgm2 = sim.vehicle.params.mass_kg, np.array(sim.vehicle.params.inertia_kgm2)
        self.base = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, BASE_BODY)
        self.throws = sorted(scenario.throws, key=lambda t: t.t_s)
        self.payload_kg, self.payload_t_s = scenario.payload_kg, scenario.payload_t_s
        self._active_until_s: float | None = None

    def __call__(self, sim) -> None:
        t_s = sim.time_s                                 # the next step's time: what we set acts on it
        if self._active_until_s is not None and t_s >= self._active_until_s - 1e-9:
            self.data.xfrc_applied[self.base] = 0.0
            self._active_until_s = None
        if self.throws and t_s >= self.throws[0].t_s:
            throw = self.throws.pop(0)
            self.data.xfrc_applied[self.base] = self._world_wrench(throw)
            self._active_until_s = t_s + THROW_S
            dv_mps = np.linalg.norm(throw.force_ned_n) * THROW_S / self.mass_kg
            dw_radps = np.linalg.norm(np.array(throw.torque_frd_nm) / self.inertia_kgm2) * THROW_S
            self._event(sim, throw_text(THROW_S, dv_mps, dw_radps))
        if self.payload_t_s is not None and t_s >= self.payload_t_s:
            self.model.body_mass[self.base] += self.payload_kg
            self.payload_t_s = None
            self._event(sim, payload_text(self.payload_kg))

    @staticmethod
    def _event(sim, text: str) -> None:
        """Log at the time of the step it first acts on."""
        if sim.log is not None:
            sim.log.event(sim.t_us, SEVERITY, text)

    def _world_wrench(self, throw: Throw) -> np.ndarray:
        """MuJoCo's world frame is x north, y west, z up; its body frame FLU: NED/FRD → both by diag(1, −1, −1)."""
        flip = np.array([1.0, -1.0, -1.0])
        r_world_body = self.data.xmat[self.base].reshape(3, 3)
        return np.concatenate([flip * throw.force_ned_n, r_world_body @ (flip * throw.torque_frd_nm)])


def fly_flight(folder: Path, seed: int, scenario: Scenario, duration_s: float) -> float:
    """Fly one scenario, logging to ``folder``; returns the sim seconds flown (an identification flight
    flies its whole manoeuvre, even past ``duration_s``)."""
    from sitl.excitation import excite
    from sitl.simulation import SimConfig, Simulation, WindConfig
    wind = WindConfig(scenario.wind_mps, scenario.wind_from_deg, scenario.gust_mps)
    sysid = scenario.manoeuvre == SYSID
    with Simulation(SimConfig(seed=seed, speedup=0, wind=wind, log_dir=folder)) as sim:
        sim.step_hooks.append(Disturbances(sim, scenario))
        ap = sim.autopilot
        left = lambda: duration_s - sim.time_s         # noqa: E731
        if not sim.wait_until(lambda: ap.estimator.converged and not ap.prearm_failures(),
                              CONVERGE_TIMEOUT_S if sysid else min(CONVERGE_TIMEOUT_S, duration_s)):
            return sim.time_s
        for result in (sim.set_mode("GUIDED"), sim.arm(), sim.takeoff(scenario.height_m)):
            if not result.ok:
                raise RuntimeError(f"corpus flight {folder}: {result.reason}")
        origin = ap.state.pos_ned_m.copy()
        origin[2] = ap.home_ned_m[2] - scenario.height_m
        if sysid:
            sim.wait_until(lambda: abs(ap.state.pos_ned_m[2] - origin[2]) < 0.2, SYSID_CLIMB_TIMEOUT_S)
            sim.run_for(SYSID_SETTLE_S)
            excite(sim)
        else:
            sim.wait_until(lambda: ap.state.pos_ned_m[2] < origin[2] + 0.3, max(0.0, left()))
        for target, hold_s in zip(scenario.targets_ned_m, scenario.hold_s):
            if left() <= 0:
                break
            sim.goto(*(origin + target))
            sim.run_for(min(hold_s, left()))
        if left() > 0:
            sim.run_for(left())
        return sim.time_s


def vehicle_params():
    """The Hummingbird's figures from its MJCF (mass and inertia size the throws and the payload)."""
    import mujoco

    from sitl.quad_mujoco import DEFAULT_MODEL_PATH, HummingbirdParams
    return HummingbirdParams.from_model(mujoco.MjModel.from_xml_path(str(DEFAULT_MODEL_PATH)))


def plan_corpus(flights: int, seed: int, duration_s: float) -> list[tuple[int, Scenario]]:
    """Each flight's simulation seed and scenario, drawn from ``seed`` (nothing is flown); flight ``i`` is an
    identification flight when ``i % SYSID_EVERY == 0``, the others' draws do not depend on that."""
    params = vehicle_params()
    plan = []
    for i, child in enumerate(np.random.SeedSequence(seed).spawn(flights)):
        rng = np.random.default_rng(child)
        flight_seed = int(rng.integers(2**31))
        plan.append((flight_seed, sysid_scenario() if i % SYSID_EVERY == 0 else
                     draw_scenario(rng, duration_s, params.mass_kg, np.array(params.inertia_kgm2))))
    return plan


@dataclass(frozen=True)
class CorpusFlight:
    """One flight of the plan, as a job for :func:`fly_planned` (in this process, a worker or on Ray)."""
    folder: Path
    seed: int
    scenario: Scenario
    duration_s: float


def fly_planned(flight: CorpusFlight) -> float:
    return fly_flight(flight.folder, flight.seed, flight.scenario, flight.duration_s)


def generate_corpus(out_dir: str | Path, flights: int, seed: int, duration_s: float = 20.0, workers: int = 1,
                    ray_address: str | None = None) -> list[Path]:
    """Fly ``flights`` seeded scenarios into ``out_dir/flight_000`` ... (overwriting those folders' logs) and
    list them in ``out_dir/corpus.json``; returns the log folders. The same ``seed`` gives the same flights,
    bit for bit, flown one after another, on ``workers`` processes or on the Ray cluster at ``ray_address``
    (:func:`flightstack.runs.parallel.run_many`; on a cluster of several machines ``out_dir`` must be a
    folder they share)."""
    from flightstack.runs.parallel import run_many
    if flights < 1 or not duration_s > 0:
        raise ValueError("flights must be ≥ 1 and duration_s > 0")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    plan = [CorpusFlight(out_dir.resolve() / f"flight_{i:03d}", flight_seed, scenario, duration_s)
            for i, (flight_seed, scenario) in enumerate(plan_corpus(flights, seed, duration_s))]
    flown = run_many(fly_planned, plan, workers, ray_address)
    listing = [{"folder": f.folder.name, "seed": f.seed, "sim_s": flown_s, "scenario": asdict(f.scenario)}
               for f, flown_s in zip(plan, flown)]
    (out_dir / CORPUS_FILE).write_text(json.dumps({"seed": seed, "duration_s": duration_s, "flights": listing},
                                                  indent=1))
    return [out_dir / f.folder.name for f in plan]


def describe(entry: dict) -> str:
    s = entry["scenario"]
    parts = [s["manoeuvre"], f"{s['height_m']:.1f} m"]
    if s["wind_mps"] > 0:
        parts.append(f"wind {s['wind_mps']:.1f} m/s gust {s['gust_mps']:.1f}")
    if s["throws"]:
        parts.append(f"{len(s['throws'])} throw(s)")
    if s["payload_t_s"] is not None:
        parts.append(f"payload {s['payload_kg']:.2f} kg at {s['payload_t_s']:.1f} s")
    return ", ".join(parts)


# ------------------------------------------------------------------------------------------------ CLI
def run_corpus(args: argparse.Namespace) -> int:
    if args.flights < 1 or not (math.isfinite(args.duration) and args.duration > 0):
        print("flightstack corpus: --flights must be at least 1 and --duration a number of seconds > 0",
              file=sys.stderr)
        return 2
    from flightstack.runs.ray_cluster import RayUnavailable
    wall = time.perf_counter()
    try:
        folders = generate_corpus(args.out, args.flights, args.seed, args.duration, args.workers, args.ray)
    except OSError as exc:
        print(f"flightstack corpus: cannot write {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    except RayUnavailable as exc:
        print(f"flightstack corpus: {exc}", file=sys.stderr)
        return 1
    listing = json.loads((Path(args.out) / CORPUS_FILE).read_text())["flights"]
    for folder, entry in zip(folders, listing):
        print(f"{folder}: {entry['sim_s']:.1f} s, {describe(entry)}")
    total_s = sum(e["sim_s"] for e in listing)
    print(f"{len(folders)} flights, {total_s:.0f} s of sim time in {time.perf_counter() - wall:.0f} s wall "
          f"-> flightstack dataset {args.out} --out corpus.parquet")
    return 0
