"""A 2.5 kg electric fixed-wing UAV simulated in JSBSim (aerodynamics, propeller, gear, WGS-84 earth).

The airframe is ``models/plane/plane.xml`` (figures and sources in ``models/plane/README.md``). One JSBSim
step of 1/400 s per physics step.

Commands. ``motor[0]`` is the throttle 0..1 (held at zero when disarmed). ``servo`` is (aileron, elevator,
rudder), each −1..1, signed so that +1 makes a positive body moment: roll right, pitch nose-up, yaw
nose-right. The rudder also steers the nose wheel (+1 turns right). The wheel brakes are on while the
throttle is zero (a parking brake that also brakes the landing roll) and off otherwise.

Motor (JSBSim's electric engine is a shaft-power source). Throttle ``u`` asks for ``u³`` of the top shaft
power, which at a fixed advance ratio gives a prop speed roughly proportional to ``u`` (what
:class:`~flightstack.actuator_command.ActuatorCommand` means by a motor command); the top power scales
with ``(V / V_nominal)³`` below the nominal supply voltage (top speed ∝ voltage, prop power ∝ speed³);
and the ESC's current limit caps the shaft torque, so the power is also at most ``τ_max · max(ω, 1 rad/s)``
(without it JSBSim's power source would spin a stopped prop up in one step). Electrical power is shaft
power over the motor+ESC efficiency, plus the avionics.

Truth, in flightstack's flat-earth conventions:

* ``pos_ned_m``: :func:`flightstack.frames.geodetic_to_ned` of JSBSim's geodetic latitude, longitude and
  altitude (the constants hoisted out of the step);
* ``vel_ned_mps`` and ``quat``: JSBSim's earth-relative velocity in the local NED frame and attitude
  relative to local NED;
* ``rate_frd_radps``: the body rate relative to the local NED frame, i.e. JSBSim's earth-relative rate
  less the transport rate ``ω_en`` of the local frame over the curved earth (≈ v/R ≈ 3e-6 rad/s, whose
  integral tilts the attitude by ~0.01° a minute, which the filter would see as a gyro bias);
* ``accel_ned_mps2``: the derivative of that NED velocity, ``R a − ω_en × v``, where ``a = (dv/dt)_body +
  ω × v`` comes from JSBSim's ``udot`` (gravity, Coriolis, centrifugal, aerodynamic, thrust and gear
  forces, gear friction included);
* ``specific_force_frd_mps2 = Rᵀ (accel_ned − g₀ down)`` with ``g₀ = 9.80665``: what an accelerometer at
  the CG reads in the flat, non-rotating world the navigation filter assumes. Defining it from the
  kinematics (rather than from the non-gravitational forces over mass) makes rates and specific force
  integrate to the truth attitude and velocity whatever JSBSim's J2 gravitation (9.8225 m/s² here) and
  the earth's rotation (centrifugal, Coriolis ~3 mm/s² at 20 m/s) do.
  Left over: ``pos_ned_m`` is the flat-earth map of the geodetic position, so its rate differs from
  ``vel_ned_mps`` by ~1e-4 of the speed per km flown north (the cos-latitude scale of east).

Launch. ``launch="runway"`` (default): at rest on the wheels. ``launch="hand"``: held still by a
thrower's hand (:mod:`sitl.hand_launch`, a force in ``external_reactions/hand``) at HOLD_HEIGHT_M, wings
level, nose slightly up, and thrown a moment after the autopilot arms; the throw is drawn from the
``reset`` generator (or given), so the same seed throws the same way.

The hot path writes and reads JSBSim property nodes held from the start (a node access costs ~0.1 µs,
a by-name lookup more) and does the arithmetic on Python floats.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import jsbsim
import numpy as np

from flightstack.actuator_command import ActuatorCommand
from flightstack.frames import GRAVITY_MPS2, earth_radii_m
from sitl.hand_launch import HOLD_HEIGHT_M, Hand, HandThrow, draw_hand_throw
from sitl.home import DEFAULT_HOME
from sitl.vehicle import TruthState

DEFAULT_MODEL_DIR = Path(__file__).resolve().parent.parent / "models"
MODEL_NAME = "plane"
PHYSICS_DT_US = 2500
SETTLE_S = 2.0                  # reset() lets the vehicle settle on its gear for this long
FT_M = 0.3048
SLUG_KG = 14.593903
HP_W = 745.69987
LBF_N = 4.4482216
LAUNCHES = ("runway", "hand")
RPM_RADPS = 2.0 * math.pi / 60.0
_MIN_SPIN_RADPS = 1.0           # below this JSBSim turns power into torque as if ω were 1 rad/s


@dataclass(frozen=True, slots=True)
class PlaneParams:
    """The vehicle's figures, read once from the JSBSim model (see models/plane/README.md for sources)."""
    physics_dt_s: float
    mass_kg: float
    wing_area_m2: float
    wingspan_m: float
    chord_m: float
    gear_height_m: float             # CG above the wheels' contact points, gear uncompressed
    max_shaft_power_w: float
    esc_torque_limit_nm: float
    motor_efficiency: float
    avionics_power_w: float
    motor_nominal_voltage_v: float
    battery_cells: int
    battery_capacity_mah: float
    battery_internal_resistance_ohm: float


def _load_fdm(model_dir: Path) -> jsbsim.FGFDMExec:
    jsbsim.FGJSBBase().debug_lvl = 0               # no start-up banner
    fdm = jsbsim.FGFDMExec(None)
    fdm.set_debug_level(0)
    aircraft_dir = model_dir / MODEL_NAME
    if not fdm.load_model_with_paths(MODEL_NAME, str(model_dir), str(aircraft_dir / "Engines"),
                                     str(aircraft_dir)):
        raise RuntimeError(f"JSBSim could not load {aircraft_dir / (MODEL_NAME + '.xml')}")
    fdm.set_dt(PHYSICS_DT_US * 1e-6)
    return fdm


def _max_shaft_power_w(model_dir: Path) -> float:
    """The electric engine's rated power (JSBSim does not expose it as a property)."""
    aircraft_dir = model_dir / MODEL_NAME
    engine = ET.parse(aircraft_dir / f"{MODEL_NAME}.xml").getroot().find("propulsion/engine").get("file")
    power = ET.parse(aircraft_dir / "Engines" / f"{engine}.xml").getroot().find("power")
    if power is None or power.get("unit", "WATTS") != "WATTS":
        raise ValueError(f"engine {engine}: expected <power unit=\"WATTS\">")
    return float(power.text)


def _read_params(fdm: jsbsim.FGFDMExec, model_dir: Path) -> PlaneParams:
    return PlaneParams(
        physics_dt_s=PHYSICS_DT_US * 1e-6,
        mass_kg=fdm["inertia/mass-slugs"] * SLUG_KG,
        wing_area_m2=fdm["metrics/Sw-sqft"] * FT_M * FT_M,
        wingspan_m=fdm["metrics/bw-ft"] * FT_M,
        chord_m=fdm["metrics/cbarw-ft"] * FT_M,
        gear_height_m=(fdm["inertia/cg-z-in"] - fdm["gear/unit/z-position"]) * 0.0254,
        max_shaft_power_w=_max_shaft_power_w(model_dir),
        esc_torque_limit_nm=fdm["sitl/esc-torque-limit-nm"],
        motor_efficiency=fdm["sitl/motor-efficiency"],
        avionics_power_w=fdm["sitl/avionics-power-w"],
        motor_nominal_voltage_v=fdm["sitl/motor-nominal-voltage-v"],
        battery_cells=round(fdm["sitl/battery-cells"]),
        battery_capacity_mah=fdm["sitl/battery-capacity-mah"],
        battery_internal_resistance_ohm=fdm["sitl/battery-internal-resistance-ohm"],
    )


_WRITE = ("fcs/throttle-cmd-norm", "fcs/roll-cmd-norm", "fcs/pitch-cmd-norm", "fcs/yaw-cmd-norm",
          "fcs/steer-cmd-norm", "fcs/left-brake-cmd-norm", "fcs/right-brake-cmd-norm",
          "atmosphere/wind-north-fps", "atmosphere/wind-east-fps", "atmosphere/wind-down-fps")
_READ = ("position/lat-geod-deg", "position/long-gc-deg", "position/geod-alt-ft",
         "velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps",
         "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
         "velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec",
         "velocities/u-fps", "velocities/v-fps", "velocities/w-fps",
         "accelerations/udot-ft_sec2", "accelerations/vdot-ft_sec2", "accelerations/wdot-ft_sec2",
         "velocities/u-aero-fps", "velocities/v-aero-fps", "velocities/w-aero-fps",
         "forces/fbz-gear-lbs")


def _clip(x: float, lo: float, hi: float) -> float:
    """Clamp, NaN → 0."""
    return hi if x > hi else (x if x > lo else (lo if x <= lo else 0.0))


class PlaneJsbsim:
    """The JSBSim plane as a :class:`sitl.vehicle.Vehicle`, on a runway at ``home`` facing
    ``runway_heading_deg`` (true, clockwise from north), or held there by hand (``launch="hand"``;
    ``throw`` fixes the throw, else ``reset`` draws it)."""

    name = "plane"
    motor_count = 1
    servo_count = 3
    physics_dt_us = PHYSICS_DT_US

    def __init__(self, home: tuple[float, float, float] = DEFAULT_HOME, runway_heading_deg: float = 0.0,
                 model_dir: str | Path | None = None, launch: str = "runway", throw: HandThrow | None = None):
        if launch not in LAUNCHES:
            raise ValueError(f"unknown launch {launch!r}; choose from {', '.join(LAUNCHES)}")
        self.launch = launch
        self._engine_mul = 1.0                    # fault injection: the motor's share of its shaft power
        self._given_throw = throw
        self.throw = throw if throw is not None or launch != "hand" else draw_hand_throw(np.random.default_rng(0))
        self.hand: Hand | None = None
        self.home = (float(home[0]), float(home[1]), float(home[2]))
        self.runway_heading_deg = float(runway_heading_deg)
        self._model_dir = Path(model_dir) if model_dir is not None else DEFAULT_MODEL_DIR
        lat0, _, alt0 = self.home
        rm, rn = earth_radii_m(lat0)
        # geodetic_to_ned(lat, lon, alt, home), expanded: metres per degree north and east, at home.
        self._m_per_deg_n = math.radians(1.0) * (rm + alt0)
        self._m_per_deg_e = math.radians(1.0) * (rn + alt0) * math.cos(math.radians(lat0))
        # Transport rate of the local NED frame, ω_en = (v_e / (R_N + h), −v_n / (R_M + h), −v_e tan φ / (R_N + h)),
        # with the radii, height and latitude of home (their change over a flight is ~1e-3 of ω_en).
        self._inv_rn_h = 1.0 / (rn + alt0)
        self._inv_rm_h = 1.0 / (rm + alt0)
        self._tan_lat = math.tan(math.radians(lat0))
        self._settle()

    # --- Vehicle protocol -------------------------------------------------------------------------

    def reset(self, rng: np.random.Generator) -> None:
        """At rest on its wheels (or in the hand) at home on a fresh JSBSim instance, prop stopped, brakes
        on, full supply voltage, t = 0. Only a hand launch without a given throw draws from ``rng`` (the
        throw); a runway start is the same every time."""
        if self.launch == "hand" and self._given_throw is None:
            self.throw = draw_hand_throw(rng)
        self._settle()

    def step(self, command: ActuatorCommand, wind_ned_mps: np.ndarray) -> None:
        throttle, roll, pitch, yaw, steer, brake_l, brake_r, wind_n, wind_e, wind_d = self._write
        u = _clip(float(command.motor[0]), 0.0, 1.0) if command.armed else 0.0
        omega = self._rpm.get_double_value() * RPM_RADPS
        p_max = self._p_max_w
        power_w = u * u * u * self._p_top_w * self._engine_mul
        torque_cap_w = self._tau_max * (omega if omega > _MIN_SPIN_RADPS else _MIN_SPIN_RADPS)
        if power_w > torque_cap_w:
            power_w = torque_cap_w
        self._shaft_power_w = power_w
        throttle.set_double_value(power_w / p_max)
        servo = command.servo
        if len(servo) >= 3:
            a, e, r = servo[:3].tolist()
            a, e, r = _clip(a, -1.0, 1.0), _clip(e, -1.0, 1.0), _clip(r, -1.0, 1.0)
        else:
            a = e = r = 0.0
        roll.set_double_value(a)
        pitch.set_double_value(e)
        yaw.set_double_value(r)
        steer.set_double_value(r)
        brake = 1.0 if u == 0.0 else 0.0
        brake_l.set_double_value(brake)
        brake_r.set_double_value(brake)
        wn, we, wd = wind_ned_mps.tolist()
        wind_n.set_double_value(wn / FT_M)
        wind_e.set_double_value(we / FT_M)
        wind_d.set_double_value(wd / FT_M)
        if self.hand is not None:
            self._push(command.armed)
        self._fdm.run()
        self._steps += 1

    def truth(self) -> TruthState:
        """Ground truth after the last step (JSBSim's state and the derivatives at it)."""
        (lat, lon, alt_ft, vn, ve, vd, phi, theta, psi, p, q, r, u, v, w, udot, vdot, wdot,
         ua, va, wa, fz_gear) = [n.get_double_value() for n in self._read]
        lat0, lon0, alt0 = self.home
        cr, sr = math.cos(phi), math.sin(phi)
        cp, sp = math.cos(theta), math.sin(theta)
        cy, sy = math.cos(psi), math.sin(psi)
        # Body FRD → local NED rotation from the Z-Y-X Euler angles.
        r00, r01, r02 = cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy
        r10, r11, r12 = cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy
        r20, r21, r22 = -sp, sr * cp, cr * cp
        ch, sh = math.cos(0.5 * phi), math.sin(0.5 * phi)
        cth, sth = math.cos(0.5 * theta), math.sin(0.5 * theta)
        cyh, syh = math.cos(0.5 * psi), math.sin(0.5 * psi)
        vn, ve, vd = vn * FT_M, ve * FT_M, vd * FT_M
        # Earth-relative acceleration in body axes, (dv/dt)_body + ω × v (m/s²), in NED ...
        bx = (udot + q * w - r * v) * FT_M
        by = (vdot + r * u - p * w) * FT_M
        bz = (wdot + p * v - q * u) * FT_M
        an = r00 * bx + r01 * by + r02 * bz
        ae = r10 * bx + r11 * by + r12 * bz
        ad = r20 * bx + r21 * by + r22 * bz
        # ... less the turning of the local NED frame: the derivative of the NED velocity, a − ω_en × v.
        wn, we = ve * self._inv_rn_h, -vn * self._inv_rm_h
        wd = -wn * self._tan_lat
        an -= we * vd - wd * ve
        ae -= wd * vn - wn * vd
        ad -= wn * ve - we * vn
        fd = ad - GRAVITY_MPS2                          # specific force a − g, NED
        buf = np.array((
            (lat - lat0) * self._m_per_deg_n, (lon - lon0) * self._m_per_deg_e, alt0 - alt_ft * FT_M,
            vn, ve, vd,
            sh * cth * cyh - ch * sth * syh, ch * sth * cyh + sh * cth * syh,
            ch * cth * syh - sh * sth * cyh, ch * cth * cyh + sh * sth * syh,
            # body rate relative to local NED: relative to the earth, less ω_en
            p - (r00 * wn + r10 * we + r20 * wd), q - (r01 * wn + r11 * we + r21 * wd),
            r - (r02 * wn + r12 * we + r22 * wd),
            an, ae, ad,
            r00 * an + r10 * ae + r20 * fd, r01 * an + r11 * ae + r21 * fd, r02 * an + r12 * ae + r22 * fd,
            ua * FT_M, va * FT_M, wa * FT_M))
        return TruthState(self._steps * PHYSICS_DT_US, buf[0:3], buf[3:6], buf[6:10], buf[10:13], buf[13:16],
                          buf[16:19], buf[19:22], fz_gear != 0.0)

    def electrical_power_w(self) -> float:
        """Shaft power of the last step over the motor+ESC efficiency, plus the avionics."""
        p = self.params
        return p.avionics_power_w + self._shaft_power_w / p.motor_efficiency

    def set_supply_voltage(self, voltage_v: float) -> None:
        """Top shaft power holds down to the nominal voltage and falls with its cube below it."""
        s = min(1.0, max(0.0, voltage_v / self.params.motor_nominal_voltage_v))
        self._p_top_w = self._p_max_w * s * s * s

    def set_thrust_scale(self, scale: tuple[float, ...]) -> None:
        """Fault injection (SIM_ENGINE_FAIL / SIM_ENGINE_MUL): the motor gives ``scale[0]`` of its shaft
        power (from the next step); 0 is an engine out."""
        if len(scale) != 1 or not 0.0 <= scale[0] <= 1.0:
            raise ValueError("thrust scale: one factor in [0, 1]")
        self._engine_mul = float(scale[0])

    # --- helpers for tests -------------------------------------------------------------------------

    @property
    def prop_speed_radps(self) -> float:
        return self._rpm.get_double_value() * RPM_RADPS

    @property
    def shaft_power_w(self) -> float:
        return self._shaft_power_w

    @property
    def fdm(self) -> jsbsim.FGFDMExec:
        """The JSBSim instance (for inspection; the vehicle rebuilds it on reset)."""
        return self._fdm

    # --- internals ---------------------------------------------------------------------------------

    def _push(self, armed: bool) -> None:
        """The hand's force for the coming step, from the state after the last."""
        lat, lon, alt_ft, vn, ve, vd = [n.get_double_value() for n in self._read[:6]]
        lat0, lon0, alt0 = self.home
        pos = ((lat - lat0) * self._m_per_deg_n, (lon - lon0) * self._m_per_deg_e, alt0 - alt_ft * FT_M)
        fn, fe, fd = self.hand.force_ned_n(self._steps * PHYSICS_DT_US * 1e-6, armed, pos,
                                           (vn * FT_M, ve * FT_M, vd * FT_M), self._gravity.get_double_value() * FT_M)
        magnitude = math.sqrt(fn * fn + fe * fe + fd * fd)
        hx, hy, hz, hmag = self._hand_nodes
        if magnitude > 0.0:
            hx.set_double_value(fn / magnitude)
            hy.set_double_value(fe / magnitude)
            hz.set_double_value(fd / magnitude)
        hmag.set_double_value(magnitude / LBF_N)

    def _settle(self) -> None:
        self._fdm = fdm = _load_fdm(self._model_dir)
        self.params = p = _read_params(fdm, self._model_dir)
        lat0, lon0, alt0 = self.home
        fdm["ic/lat-geod-deg"] = lat0
        fdm["ic/long-gc-deg"] = lon0
        fdm["ic/terrain-elevation-ft"] = alt0 / FT_M
        fdm["ic/h-agl-ft"] = p.gear_height_m / FT_M       # wheels touching, springs unloaded
        fdm["ic/psi-true-deg"] = self.runway_heading_deg
        for name in ("ic/u-fps", "ic/v-fps", "ic/w-fps", "ic/p-rad_sec", "ic/q-rad_sec", "ic/r-rad_sec",
                     "ic/phi-deg", "ic/theta-deg"):
            fdm[name] = 0.0
        if self.launch == "hand":
            fdm["ic/h-agl-ft"] = HOLD_HEIGHT_M / FT_M
            fdm["ic/theta-deg"] = math.degrees(self.throw.pitch_rad)
        if not fdm.run_ic():
            raise RuntimeError("JSBSim rejected the initial conditions")
        pm = fdm.get_property_manager()
        self._write = tuple(pm.get_node(n) for n in _WRITE)
        self._read = tuple(pm.get_node(n) for n in _READ)
        self._rpm = pm.get_node("propulsion/engine/propeller-rpm")
        self._gravity = pm.get_node("accelerations/gravity-ft_sec2")
        self._hand_nodes = tuple(pm.get_node(f"external_reactions/hand/{n}") for n in ("x", "y", "z", "magnitude"))
        self.hand = None
        if self.launch == "hand":
            self.hand = Hand(self.throw, (0.0, 0.0, -HOLD_HEIGHT_M), math.radians(self.runway_heading_deg), p.mass_kg)
        self._p_max_w = self._p_top_w = p.max_shaft_power_w
        self._tau_max = p.esc_torque_limit_nm
        self._shaft_power_w = 0.0
        self._steps = 0
        idle = ActuatorCommand(t_us=0, armed=False, motor=np.zeros(1), servo=np.zeros(3))
        still = np.zeros(3)
        for _ in range(round(SETTLE_S * 1e6 / PHYSICS_DT_US)):
            self.step(idle, still)
        self._steps = 0
        if self.hand is not None:           # the settle's hold, forgotten
            self.hand = Hand(self.throw, self.hand.hold_ned_m, math.radians(self.runway_heading_deg), p.mass_kg)
