"""The lockstep SITL: physics, sensors and the autopilot advance together in fixed steps of sim time.

One step (``physics_dt_us``, 2.5 ms for the Hummingbird): wind → vehicle truth → sensors →
``autopilot.step`` → vehicle physics → battery → flight-log row → step hooks (the MAVLink endpoint).
Sim time never depends on wall time: ``speedup`` only decides how long the loop sleeps between steps
(1 = wall clock, N = N× faster, 0 = as fast as possible), so the same seed and inputs give the same
flight, bit for bit, at any speedup.

This is also the Python API for scripts and tests::

    with Simulation(SimConfig(seed=1, speedup=0)) as sim:
        sim.wait_until(lambda: sim.autopilot.estimator.converged, timeout_s=20)
        sim.set_mode("GUIDED"); sim.arm(); sim.takeoff(10)
        sim.wait_until(lambda: sim.truth.pos_ned_m[2] < -9.5, timeout_s=20)
        sim.land(); sim.wait_until(lambda: not sim.autopilot.armed, timeout_s=60)
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

import flightstack
from flightstack.autopilot import Autopilot
from flightstack.command_result import CommandResult
from flightstack.copter.copter import Copter
from flightstack.copter.trace import TRACE_COLUMNS
from flightstack.estimation.innovations import INNOVATION_COLUMNS
from flightstack.events import Event
from flightstack.logs.flight_log import FlightLogWriter
from flightstack.params import ParamStore, default_store
from flightstack.sensor_sample import SensorSample
from sitl.battery import Battery
from sitl.faults import SimFaults
from sitl.home import DEFAULT_HOME
from sitl.quad_mujoco import QuadMujoco
from sitl.sensor_suite import SensorConfig, SensorSuite
from sitl.truth_estimator import TruthEstimator
from sitl.vehicle import TruthState, Vehicle
from sitl.wind import Wind

if TYPE_CHECKING:
    from flightstack.policy.policy import Policy

PACE_CHECK_US = 10_000                         # how often (sim time) the pacer compares clocks


@dataclass
class WindConfig:
    speed_mps: float = 0.0
    from_dir_deg: float = 0.0
    gust_mps: float = 0.0


@dataclass
class SimConfig:
    vehicle: str = "quad"
    seed: int = 0
    home: tuple[float, float, float] = DEFAULT_HOME
    heading_deg: float = 0.0                   # the vehicle's heading at rest (a plane's runway), true north
    launch: str = "runway"                     # a plane's start: "runway" or "hand" (held, thrown after arming)
    speedup: float = 1.0
    duration_s: float | None = None
    log_dir: str | Path | None = None
    wind: WindConfig = field(default_factory=WindConfig)
    state_source: str = "ekf"                  # "ekf" (the autopilot's own estimate) or "truth"
    params_path: str | Path | None = None
    sensors: SensorConfig = field(default_factory=SensorConfig)
    policy_path: str | Path | None = None      # a policy file, loaded at start to run in shadow
    policy: Policy | None = None               # or, from Python, an already loaded Policy (a subclass)
    policy_span: str | None = None             # the span the policy must have, e.g. "attitude..rate"
    controller: str = "pid"                    # "neural": NN_ENABLE starts at 1 (needs a policy)


@dataclass(frozen=True)
class VehicleKind:
    """A simulated airframe, the autopilot that flies it, and whether it carries a pitot."""
    physics: Callable[[SimConfig], Vehicle]
    autopilot: Callable[[ParamStore, object], Autopilot]
    airspeed_sensor: bool = False


def _plane(config: SimConfig) -> Vehicle:
    from sitl.plane_jsbsim import PlaneJsbsim          # JSBSim loads only when a plane flies
    return PlaneJsbsim(config.home, config.heading_deg, launch=config.launch)


def _plane_autopilot(params: ParamStore, estimator) -> Autopilot:
    from flightstack.plane.plane import Plane
    return Plane(params, estimator)


VEHICLES: dict[str, VehicleKind] = {"quad": VehicleKind(lambda config: QuadMujoco(), Copter),
                                    "plane": VehicleKind(_plane, _plane_autopilot, airspeed_sensor=True)}


def _make_estimator(config: SimConfig, params: ParamStore, truth: Callable[[], TruthState], airspeed: bool):
    if config.state_source == "truth":
        return TruthEstimator(truth, config.home, airspeed)
    if config.state_source == "ekf":
        from flightstack.estimation.ins import InertialNav
        return InertialNav(params)
    raise ValueError(f"unknown state source {config.state_source!r} (ekf or truth)")


class Simulation:
    def __init__(self, config: SimConfig | None = None, **overrides):
        self.config = config = config or SimConfig(**overrides)
        if config.vehicle not in VEHICLES:
            raise ValueError(f"unknown vehicle {config.vehicle!r}; choose from {sorted(VEHICLES)}")
        if config.launch != "runway" and config.vehicle != "plane":
            raise ValueError(f"launch {config.launch!r} is for the plane only")
        seeds = np.random.SeedSequence(config.seed).spawn(3)
        vehicle_rng, sensor_rng, wind_rng = (np.random.default_rng(s) for s in seeds)
        kind = VEHICLES[config.vehicle]
        self.vehicle: Vehicle = kind.physics(config)
        self.vehicle.reset(vehicle_rng)
        self.dt_us = self.vehicle.physics_dt_us
        vp = self.vehicle.params
        self.battery = Battery(capacity_mah=vp.battery_capacity_mah, cells=vp.battery_cells,
                               internal_resistance_ohm=vp.battery_internal_resistance_ohm)
        sensors = config.sensors
        if kind.airspeed_sensor and not sensors.airspeed.enabled:
            sensors = replace(sensors, airspeed=replace(sensors.airspeed, enabled=True))
        self.sensors = SensorSuite(sensors, config.home, sensor_rng, self.dt_us)
        w = config.wind
        self.wind = Wind(w.speed_mps, w.from_dir_deg, w.gust_mps, wind_rng, self.dt_us * 1e-6)
        self.params = default_store(config.params_path, config.vehicle)
        estimator = _make_estimator(config, self.params, lambda: self.truth, kind.airspeed_sensor)
        self.autopilot: Autopilot = kind.autopilot(self.params, estimator)
        self._load_policy(config)
        self.t_us = 0
        self.wind_ned_mps = np.zeros(3)
        self.truth: TruthState = self.vehicle.truth()
        self.last_sample: SensorSample | None = None
        self.step_hooks: list[Callable[[Simulation], None]] = []
        self.faults = SimFaults(self)          # the SIM_* parameters, and the autopilot's failure injector
        self.autopilot.failure_injector = self.faults
        self.idle: Callable[[float], None] = time.sleep   # how the pacer waits (MAVLink serves its links then)
        self._stop = False
        self._wall_start: float | None = None
        self._sim_start_us = 0
        self.log: FlightLogWriter | None = None
        self.mavlink = None                    # MavlinkEndpoint, once attach_mavlink() is called
        nn = self.autopilot.nn
        self._nn_sizes = (nn.policy.obs_size, nn.policy.action_size) if nn is not None else None
        self._state_columns = STATE_COLUMNS + list(self.autopilot.trace_columns)
        self.log_columns = self._state_columns + (nn_log_columns(*self._nn_sizes) if nn is not None else [])
        self._row = np.zeros(len(self.log_columns))
        if config.log_dir is not None:
            self.log = FlightLogWriter(config.log_dir, self.log_columns, self._run_metadata(),
                                       flush_rows=round(1e6 / self.dt_us))
            self.autopilot.events.subscribe(self._log_event)

    def _load_policy(self, config: SimConfig) -> None:
        """Load the configured policy into the autopilot; a bad file raises PolicyFileError (a ValueError)."""
        if config.controller not in ("pid", "neural"):
            raise ValueError(f"unknown controller {config.controller!r} (pid or neural)")
        if config.policy_path is not None and config.policy is not None:
            raise ValueError("give policy_path or policy, not both")
        policy = config.policy
        if config.policy_path is not None:
            from flightstack.policy.policy_file import load_policy
            policy = load_policy(config.policy_path, vehicle=config.vehicle, span=config.policy_span)
        if policy is not None:
            result = self.autopilot.load_policy(policy, span=config.policy_span)
            if not result.ok:
                raise ValueError(result.reason)
        if config.controller == "neural":
            if policy is None:
                raise ValueError("controller 'neural' needs a policy")
            from flightstack.policy.nn_params import DEFAULT_NN_MODES, flyable_modes_mask
            if self.params["NN_IN_MODES"] == DEFAULT_NN_MODES:   # unless a parameter file chose the modes
                self.params.set("NN_IN_MODES", flyable_modes_mask(policy.span.first), persist=False)
            self.params.set("NN_ENABLE", 1, persist=False)

    # ---------------------------------------------------------------- stepping
    def step(self) -> None:
        """Advance the whole system by one physics step."""
        self.wind_ned_mps = self.wind.sample()
        sample = self.sensors.sample(self.t_us, self.truth, self.battery)
        command = self.autopilot.step(sample)
        self.vehicle.step(command, self.wind_ned_mps)
        dt_s = self.dt_us * 1e-6
        self.battery.step(self.vehicle.electrical_power_w(), dt_s)
        self.vehicle.set_supply_voltage(self.battery.voltage_v)
        self.last_sample = sample
        if self.log is not None:
            self._log_row(sample)
        self.t_us += self.dt_us
        self.truth = self.vehicle.truth()
        for hook in self.step_hooks:
            hook(self)

    def run_for(self, seconds: float) -> None:
        self._run(self.t_us + round(seconds * 1e6), None)

    def wait_until(self, condition: Callable[[], bool], timeout_s: float) -> bool:
        """Step until ``condition()`` holds (checked every step); False if sim time ran out first."""
        return self._run(self.t_us + round(timeout_s * 1e6), condition)

    def run(self) -> None:
        """Run until ``duration_s`` (forever if None) or :meth:`stop`."""
        d = self.config.duration_s
        self._run(None if d is None else round(d * 1e6), None)

    def stop(self) -> None:
        self._stop = True

    def _run(self, until_us: int | None, condition: Callable[[], bool] | None) -> bool:
        self._stop = False
        self._wall_start, self._sim_start_us = time.perf_counter(), self.t_us
        next_pace_us = self.t_us + PACE_CHECK_US
        while not self._stop and (until_us is None or self.t_us < until_us):
            self.step()
            if condition is not None and condition():
                return True
            if self.config.speedup > 0 and self.t_us >= next_pace_us:
                next_pace_us = self.t_us + PACE_CHECK_US
                self._pace()
        return condition is None

    def _pace(self) -> None:
        """Sleep until wall time catches up with sim time / speedup."""
        ahead_s = ((self.t_us - self._sim_start_us) * 1e-6 / self.config.speedup
                   - (time.perf_counter() - self._wall_start))
        if ahead_s > 0:
            self.idle(ahead_s)

    @property
    def time_s(self) -> float:
        return self.t_us * 1e-6

    # ---------------------------------------------------------------- scripting conveniences
    def set_mode(self, mode: str | int) -> CommandResult:
        """A mode by name ("GUIDED") or number (the vehicle's ArduPilot custom mode)."""
        return self.autopilot.set_mode(mode)

    def arm(self, force: bool = False) -> CommandResult:
        return self.autopilot.arm(force)

    def takeoff(self, height_m: float) -> CommandResult:
        return self.autopilot.takeoff(height_m)

    def goto(self, north_m: float, east_m: float, down_m: float, speed_mps: float | None = None) -> CommandResult:
        return self.autopilot.goto(np.array([north_m, east_m, down_m]), speed_mps)

    def land(self) -> CommandResult:
        return self.autopilot.land()

    def rtl(self) -> CommandResult:
        return self.autopilot.rtl()

    @property
    def state(self):
        """The autopilot's state estimate (what its controllers fly on)."""
        return self.autopilot.state

    # ---------------------------------------------------------------- logging
    def _run_metadata(self) -> dict:
        c = self.config
        run = {"flightstack_version": flightstack.__version__, "vehicle": c.vehicle, "seed": c.seed,
               "home": list(c.home), "wind": asdict(c.wind), "state_source": c.state_source,
               "physics_dt_us": self.dt_us, "sensors": json.loads(json.dumps(asdict(c.sensors), default=str)),
               "params": self.params.as_dict()}
        nn = self.autopilot.nn
        if nn is not None:
            run["policy"] = {"path": str(nn.policy.path) if nn.policy.path else None, "card": nn.policy.card}
        return run

    def _log_event(self, event: Event) -> None:
        self.log.event(event.t_us, int(event.severity), event.text)

    def _log_row(self, s: SensorSample) -> None:
        r, t, e = self._row, self.truth, self.autopilot.state
        r[0] = self.t_us * 1e-6
        r[1:4] = s.imu.gyro_radps
        r[4:7] = s.imu.accel_mps2
        r[7:14] = ((s.gps.lat_deg, s.gps.lon_deg, s.gps.alt_m, *s.gps.vel_ned_mps, s.gps.fix_type)
                   if s.gps is not None else math.nan)
        r[14] = s.baro.pressure_pa if s.baro is not None else math.nan
        r[15:18] = s.mag.field_gauss if s.mag is not None else math.nan
        r[18:20] = (s.battery.voltage_v, s.battery.current_a) if s.battery is not None else math.nan
        r[20:23] = e.pos_ned_m
        r[23:26] = e.vel_ned_mps
        r[26:30] = e.quat
        r[30:33] = e.rate_frd_radps
        r[33:36] = t.pos_ned_m
        r[36:39] = t.vel_ned_mps
        r[39:43] = t.quat
        r[43:46] = t.rate_frd_radps
        r[46:49] = self.wind_ned_mps
        r[49:len(STATE_COLUMNS)] = self.autopilot.estimator.innovations
        r[len(STATE_COLUMNS):len(self._state_columns)] = self.autopilot.trace
        if self._nn_sizes is not None:
            self._log_policy(r, len(self._state_columns))
        self.log.append(r)

    def _log_policy(self, r: np.ndarray, start: int) -> None:
        nn, (n_obs, n_act) = self.autopilot.nn, self._nn_sizes
        if nn is None or (nn.policy.obs_size, nn.policy.action_size) != (n_obs, n_act):
            r[start:] = math.nan          # a policy loaded later with other sizes does not fit the columns
            return
        r[start:start + n_obs] = nn.obs
        r[start + n_obs:start + n_obs + n_act] = nn.action
        r[start + n_obs + n_act] = nn.ran_at_us == self.t_us
        r[start + n_obs + n_act + 1] = nn.inference_s * 1e6
        r[start + n_obs + n_act + 2:] = nn.trim.trim_ned_m if nn.trim is not None and nn.flying else 0.0

    # ---------------------------------------------------------------- MAVLink
    def attach_mavlink(self, urls: list[str] | tuple[str, ...] | None = None, signing_key: bytes | None = None):
        """Serve MAVLink on ``urls`` (default: PX4 SITL's udpout 14550 and 14540) from a step hook, with
        SIM_STATE from the ground truth and a ``flight.tlog`` in the log folder; closed by :meth:`close`."""
        from flightstack.mavlink.endpoint import DEFAULT_URLS, MavlinkEndpoint
        from flightstack.mavlink.tlog import TLOG_FILE
        tlog = Path(self.config.log_dir) / TLOG_FILE if self.config.log_dir is not None else None
        self.mavlink = endpoint = MavlinkEndpoint(self.autopilot, urls or DEFAULT_URLS, signing_key=signing_key,
                                                  tlog_path=tlog, truth=lambda: self.truth,
                                                  truth_origin=self.config.home)
        self.step_hooks.append(lambda sim: endpoint.update(sim.last_sample))
        self.idle = endpoint.idle
        self.faults.attach_link(endpoint)
        return endpoint

    def close(self) -> None:
        if self.mavlink is not None:
            self.mavlink.close()
            self.mavlink = None
            self.idle = time.sleep
        if self.log is not None:
            self.log.close()
            self.log = None

    def __enter__(self) -> "Simulation":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _vec(prefix: str, axes: str, unit: str) -> list[str]:
    return [f"{prefix}_{a}_{unit}" for a in axes]


def nn_log_columns(obs_size: int, action_size: int) -> list[str]:
    """Columns added when a policy is loaded at start: its observation and action (held between its
    calls), whether it was called this step, the call's inference wall time, and the position setpoint
    trim (NED; zero while the policy does not fly, and for a span that has none)."""
    return ([f"nn_obs_{i}" for i in range(obs_size)] + [f"nn_act_{i}" for i in range(action_size)]
            + ["nn_called", "nn_infer_us"] + _vec("nn_trim", "ned", "m"))


#: flight-log step columns every vehicle writes (see flightstack/logs/README.md for the naming convention),
#: followed by its autopilot's trace columns
STATE_COLUMNS = (
    ["t_s"] + _vec("imu_gyro", "xyz", "radps") + _vec("imu_accel", "xyz", "mps2")
    + ["gps_lat_deg", "gps_lon_deg", "gps_alt_m", "gps_vel_n_mps", "gps_vel_e_mps", "gps_vel_d_mps", "gps_fix"]
    + ["baro_pressure_pa"] + _vec("mag", "xyz", "gauss") + ["batt_voltage_v", "batt_current_a"]
    + _vec("est_pos", "ned", "m") + _vec("est_vel", "ned", "mps") + [f"est_q{a}" for a in "xyzw"]
    + _vec("est_rate", "xyz", "radps")
    + _vec("truth_pos", "ned", "m") + _vec("truth_vel", "ned", "mps") + [f"truth_q{a}" for a in "xyzw"]
    + _vec("truth_rate", "xyz", "radps") + _vec("wind", "ned", "mps") + list(INNOVATION_COLUMNS)
)
#: the quad's flight-log step columns
LOG_COLUMNS = STATE_COLUMNS + TRACE_COLUMNS
