"""The AscTec Hummingbird quadrotor simulated in MuJoCo (rigid body and ground contact), with rotor,
drag and power models computed here and applied through the MJCF's actuators.

Frames. MuJoCo is z-up: its world is x = North, y = West, z = Up and the body is x = forward, y = left,
z = up (FLU). With D = diag(1, -1, -1):

* ``p_ned = D p_mj`` (same for velocity and acceleration), ``v_frd = D v_flu`` (and body rates);
* the FRD→NED quaternion is ``R_ned←frd = D R_mj D``, i.e. scalar-last ``(qx, -qy, -qz, qw)`` of MuJoCo's
  body quaternion ``(qw, qx, qy, qz)``;
* MuJoCo's free joint holds the linear velocity in world axes and the angular velocity in body axes.

Per physics step (RotorS model): each rotor's speed follows its command through a first-order lag
(exact exponential discretisation, spin-up and spin-down time constants), gives thrust ``k_f ω²`` along
body up and reaction torque ``k_m T`` opposite to its spin (actuator gear), rotor drag ``-|ω| c_d v⊥`` and
rolling moment ``-|ω| c_rm v⊥`` (``v⊥`` the air-relative body velocity perpendicular to the rotor axis,
taken at the centre of mass), plus fuselage drag ``-½ ρ CdA |v_air| v_air``. In yaw the rotor drag is
taken at each rotor hub, which moves at ``r l`` round the centre of mass (RotorS applies the drag at each
rotor link's own velocity): ``-Σ|ω_i| c_d l² r`` about body z, the damping that bounds the spin of a
vehicle flying on two same-handed rotors. Air-relative velocity is vehicle velocity minus wind. All
vehicle figures come from ``models/hummingbird/hummingbird.xml``.

Truth's specific force is ``Rᵀ (a − g)`` from MuJoCo's constrained acceleration ``qacc`` (contact
forces included), which is what an accelerometer sensor would report without a sensor pass per step.

The hot path is scalar Python on cached MuJoCo array views: at this size numpy calls cost more than
the arithmetic they would replace.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from flightstack.actuator_command import ActuatorCommand
from flightstack.learning.quad_model import QuadModel
from sitl.vehicle import TruthState

DEFAULT_MODEL_PATH = Path(__file__).resolve().parent.parent / "models" / "hummingbird" / "hummingbird.xml"
ROTOR_COUNT = 4
SETTLE_S = 1.0      # reset() lets the vehicle drop onto its feet and come to rest for this long
_BASE_BODY = "base"


def _numeric(model: mujoco.MjModel, name: str) -> float:
    idx = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if idx < 0:
        raise KeyError(f"MJCF custom numeric {name!r} missing")
    return float(model.numeric_data[model.numeric_adr[idx]])


@dataclass(frozen=True, slots=True)
class HummingbirdParams:
    """The vehicle's figures, read once from the MJCF (see the comments there for sources)."""
    physics_dt_s: float
    gravity_mps2: float
    mass_kg: float                                   # whole vehicle, rotors included
    body_inertia_kgm2: tuple[float, float, float]    # body without rotors, principal (FLU = FRD diag)
    arm_length_m: float
    rotor_pos_frd_m: tuple[tuple[float, float, float], ...]
    rotor_spin_ccw: tuple[bool, ...]                 # seen from above
    thrust_coeff: float                              # N/(rad/s)^2
    moment_coeff_m: float                            # reaction torque per newton of thrust
    max_rotor_speed_radps: float
    motor_tau_up_s: float
    motor_tau_down_s: float
    rotor_drag_coeff: float                          # N s^2/(rad m)
    rolling_moment_coeff: float                      # N s^2/rad
    rotor_radius_m: float
    rotor_figure_of_merit: float
    motor_efficiency: float
    avionics_power_w: float
    motor_nominal_voltage_v: float
    air_density_kgpm3: float
    fuselage_cda_m2: float
    battery_cells: int
    battery_capacity_mah: float
    battery_internal_resistance_ohm: float
    inertia_kgm2: tuple[float, float, float]         # whole vehicle, rotors included, about its centre of mass

    @property
    def max_thrust_per_rotor_n(self) -> float:
        return self.thrust_coeff * self.max_rotor_speed_radps ** 2

    @property
    def hover_thrust_per_rotor_n(self) -> float:
        return self.mass_kg * self.gravity_mps2 / ROTOR_COUNT

    @property
    def hover_command(self) -> float:
        """Motor command (fraction of top speed) that holds hover."""
        return math.sqrt(self.hover_thrust_per_rotor_n / self.max_thrust_per_rotor_n)

    @property
    def rotor_disc_area_m2(self) -> float:
        return math.pi * self.rotor_radius_m ** 2

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> "HummingbirdParams":
        base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, _BASE_BODY)
        pos_frd, spin_ccw, moment = [], [], []
        for i in range(ROTOR_COUNT):
            site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"rotor{i}")
            body = model.site_bodyid[site]
            x, y, z = model.body_pos[body] + model.site_pos[site]
            pos_frd.append((float(x), float(-y), float(-z)))
            gear_yaw = float(model.actuator_gear[mujoco.mj_name2id(
                model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"thrust{i}"), 5])
            spin_ccw.append(gear_yaw < 0.0)     # CCW rotor → reaction torque about -z (FLU)
            moment.append(abs(gear_yaw))
        return cls(
            physics_dt_s=float(model.opt.timestep),
            gravity_mps2=float(-model.opt.gravity[2]),
            mass_kg=float(model.body_subtreemass[base]),
            body_inertia_kgm2=tuple(float(v) for v in model.body_inertia[base]),
            arm_length_m=float(np.mean([math.hypot(p[0], p[1]) for p in pos_frd])),
            rotor_pos_frd_m=tuple(pos_frd),
            rotor_spin_ccw=tuple(spin_ccw),
            thrust_coeff=_numeric(model, "rotor_thrust_coeff"),
            moment_coeff_m=float(np.mean(moment)),
            max_rotor_speed_radps=_numeric(model, "rotor_max_speed_radps"),
            motor_tau_up_s=_numeric(model, "motor_tau_up_s"),
            motor_tau_down_s=_numeric(model, "motor_tau_down_s"),
            rotor_drag_coeff=_numeric(model, "rotor_drag_coeff"),
            rolling_moment_coeff=_numeric(model, "rolling_moment_coeff"),
            rotor_radius_m=_numeric(model, "rotor_radius_m"),
            rotor_figure_of_merit=_numeric(model, "rotor_figure_of_merit"),
            motor_efficiency=_numeric(model, "motor_efficiency"),
            avionics_power_w=_numeric(model, "avionics_power_w"),
            motor_nominal_voltage_v=_numeric(model, "motor_nominal_voltage_v"),
            air_density_kgpm3=_numeric(model, "air_density_kgpm3"),
            fuselage_cda_m2=_numeric(model, "fuselage_cda_m2"),
            battery_cells=int(_numeric(model, "battery_cells")),
            battery_capacity_mah=_numeric(model, "battery_capacity_mah"),
            battery_internal_resistance_ohm=_numeric(model, "battery_internal_resistance_ohm"),
            inertia_kgm2=_subtree_inertia(model, base),
        )

    def quad_model(self) -> QuadModel:
        """The figures the learning pipeline identifies and trains on (:class:`QuadModel`)."""
        return QuadModel(mass_kg=self.mass_kg, inertia_kgm2=self.inertia_kgm2, arm_length_m=self.arm_length_m,
                         thrust_coeff=self.thrust_coeff, moment_coeff_m=self.moment_coeff_m,
                         max_rotor_speed_radps=self.max_rotor_speed_radps, motor_tau_up_s=self.motor_tau_up_s,
                         motor_tau_down_s=self.motor_tau_down_s, rotor_drag_coeff=self.rotor_drag_coeff,
                         gravity_mps2=self.gravity_mps2, rolling_moment_coeff=self.rolling_moment_coeff,
                         fuselage_drag_kgpm=0.5 * self.air_density_kgpm3 * self.fuselage_cda_m2)


def _subtree_inertia(model: mujoco.MjModel, root: int) -> tuple[float, float, float]:
    """Principal moments (FRD = FLU diagonal) of ``root`` and the bodies welded to it, about the root's
    centre of mass: each body's diagonal inertia plus its mass times its squared offset (parallel axes)."""
    centre = model.body_ipos[root]
    total = np.array(model.body_inertia[root], dtype=float)
    for body in range(model.nbody):
        if body != root and model.body_parentid[body] == root:
            d = model.body_pos[body] + model.body_ipos[body] - centre
            total += model.body_inertia[body] + model.body_mass[body] * (d @ d - d * d)
    return tuple(float(v) for v in total)


class QuadMujoco:
    """The Hummingbird as a :class:`sitl.vehicle.Vehicle`, stepped at the MJCF's timestep."""

    name = "quad"
    motor_count = ROTOR_COUNT
    servo_count = 0

    def __init__(self, model_path: str | Path | None = None):
        self.model = mujoco.MjModel.from_xml_path(str(model_path or DEFAULT_MODEL_PATH))
        self.data = mujoco.MjData(self.model)
        self.params = p = HummingbirdParams.from_model(self.model)
        self.physics_dt_us = round(p.physics_dt_s * 1e6)
        if abs(self.physics_dt_us - p.physics_dt_s * 1e6) > 1e-6:
            raise ValueError(f"MJCF timestep {p.physics_dt_s} s is not a whole number of microseconds")
        m, d = self.model, self.data
        base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, _BASE_BODY)
        jnt = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "root")
        qadr, vadr = m.jnt_qposadr[jnt], m.jnt_dofadr[jnt]
        # Views into MuJoCo's buffers, taken once (their memory lives as long as self.data).
        self._qpos = d.qpos[qadr:qadr + 7]
        self._qvel = d.qvel[vadr:vadr + 6]
        self._qacc = d.qacc[vadr:vadr + 3]
        self._xmat = d.xmat[base]
        names = [f"thrust{i}" for i in range(ROTOR_COUNT)] + ["drag_fx", "drag_fy", "drag_fz", "roll_mx",
                                                               "roll_my", "drag_mz"]
        act = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in names]
        if act != list(range(len(names))) or m.nu != len(names):
            raise ValueError(f"MJCF actuators must be exactly {names}, in that order")
        self._ctrl = memoryview(d.ctrl)     # element writes through a memoryview skip numpy's overhead
        # Step constants.
        self._omega_max = p.max_rotor_speed_radps
        self._alpha_up = -math.expm1(-p.physics_dt_s / p.motor_tau_up_s)
        self._alpha_down = -math.expm1(-p.physics_dt_s / p.motor_tau_down_s)
        self._kf = p.thrust_coeff
        self._kf_rotor = (p.thrust_coeff,) * ROTOR_COUNT    # per rotor: k_f × its thrust multiplier
        self._cd = p.rotor_drag_coeff
        self._crm = p.rolling_moment_coeff
        self._cd_yaw = p.rotor_drag_coeff * p.arm_length_m ** 2
        self._half_rho_cda = 0.5 * p.air_density_kgpm3 * p.fuselage_cda_m2
        self._power_per_t15 = 1.0 / (math.sqrt(2.0 * p.air_density_kgpm3 * p.rotor_disc_area_m2)
                                     * p.rotor_figure_of_merit * p.motor_efficiency)
        self._g = p.gravity_mps2
        self._settle()                                 # also sets the rotor, supply, wind and time state

    # --- Vehicle protocol -------------------------------------------------------------------------

    def reset(self, rng: np.random.Generator) -> None:
        """At rest on its feet at home, rotors stopped, full supply voltage, t = 0. The start is the
        same every time, so ``rng`` is not drawn from."""
        self._settle()

    def step(self, command: ActuatorCommand, wind_ned_mps: np.ndarray) -> None:
        m, d = self.model, self.data
        mujoco.mj_step1(m, d)                          # kinematics of the current state
        w0, w1, w2, w3 = self._omega
        a_up, a_down = self._alpha_up, self._alpha_down
        if command.armed:                              # rotor speed targets, NaN → 0
            top, omega_max = self._top_frac, self._omega_max
            c0, c1, c2, c3 = command.motor.tolist()
            c0 = (top if c0 > top else (c0 if c0 > 0.0 else 0.0)) * omega_max
            c1 = (top if c1 > top else (c1 if c1 > 0.0 else 0.0)) * omega_max
            c2 = (top if c2 > top else (c2 if c2 > 0.0 else 0.0)) * omega_max
            c3 = (top if c3 > top else (c3 if c3 > 0.0 else 0.0)) * omega_max
        else:
            c0 = c1 = c2 = c3 = 0.0
        # First-order lag, exact for a target held over the step; unrolled, it runs 400 times a second.
        w0 += (c0 - w0) * (a_up if c0 > w0 else a_down)
        w1 += (c1 - w1) * (a_up if c1 > w1 else a_down)
        w2 += (c2 - w2) * (a_up if c2 > w2 else a_down)
        w3 += (c3 - w3) * (a_up if c3 > w3 else a_down)
        self._omega = (w0, w1, w2, w3)
        wn, we, wd = wind_ned_mps.tolist()
        self._wind_mj = (wn, -we, -wd)
        self._apply_forces()
        mujoco.mj_step2(m, d)                          # accelerations, contacts, integration
        self._steps += 1

    def truth(self) -> TruthState:
        """Ground truth after the last step: state at the new time; acceleration and specific force
        are those of the step just taken (they are what moved the state there)."""
        px, py, pz, qw, qx, qy, qz = self._qpos.tolist()
        vx, vy, vz, rx, ry, rz = self._qvel.tolist()
        ax, ay, az = self._qacc.tolist()
        r = self._xmat.tolist()                        # attitude at which qacc was computed
        fz_up = az + self._g                           # specific force in world axes: a − g
        sfx = r[0] * ax + r[3] * ay + r[6] * fz_up
        sfy = r[1] * ax + r[4] * ay + r[7] * fz_up
        sfz = r[2] * ax + r[5] * ay + r[8] * fz_up
        wx, wy, wz = self._wind_mj
        ux, uy, uz = vx - wx, vy - wy, vz - wz          # air-relative velocity, world axes
        # ... into body axes at the new attitude: v' = v + w t + q × t, t = 2 q × v, q = −q_vec (inverse)
        tx = 2.0 * (qz * uy - qy * uz)
        ty = 2.0 * (qx * uz - qz * ux)
        tz = 2.0 * (qy * ux - qx * uy)
        bx = ux + qw * tx - qy * tz + qz * ty
        by = uy + qw * ty - qz * tx + qx * tz
        bz = uz + qw * tz - qx * ty + qy * tx
        buf = np.array((px, -py, -pz, vx, -vy, -vz, qx, -qy, -qz, qw, rx, -ry, -rz, ax, -ay, -az,
                        sfx, -sfy, -sfz, bx, -by, -bz))
        on_ground = self.data.ncon > 0                 # the floor is the only thing the feet and hub touch
        return TruthState(self._steps * self.physics_dt_us, buf[0:3], buf[3:6], buf[6:10], buf[10:13],
                          buf[13:16], buf[16:19], buf[19:22], on_ground)

    def electrical_power_w(self) -> float:
        """Momentum-theory hover power of each rotor at its present thrust, ``T^1.5 / sqrt(2 ρ A)``,
        over figure of merit and motor efficiency, plus the avionics."""
        t0, t1, t2, t3 = self._thrust
        induced = t0 * math.sqrt(t0) + t1 * math.sqrt(t1) + t2 * math.sqrt(t2) + t3 * math.sqrt(t3)
        return self.params.avionics_power_w + self._power_per_t15 * induced

    def set_supply_voltage(self, voltage_v: float) -> None:
        """Top rotor speed holds down to the nominal voltage and falls in proportion below it."""
        self._top_frac = min(1.0, max(0.0, voltage_v / self.params.motor_nominal_voltage_v))

    # --- helpers for tests and learning ------------------------------------------------------------

    def set_thrust_scale(self, scale: tuple[float, ...]) -> None:
        """Fault injection: rotor ``i`` gives ``scale[i]`` of its thrust (and reaction torque) at any speed —
        a damaged propeller or a weak motor; 0 is a dead rotor (SIM_ENGINE_FAIL / SIM_ENGINE_MUL)."""
        if len(scale) != ROTOR_COUNT or not all(0.0 <= s <= 1.0 for s in scale):
            raise ValueError(f"thrust scale: {ROTOR_COUNT} factors in [0, 1]")
        self._kf_rotor = tuple(self._kf * float(s) for s in scale)

    @property
    def rotor_speed_radps(self) -> np.ndarray:
        return np.array(self._omega)

    def set_state(self, pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray, quat: np.ndarray,
                  rate_frd_radps: np.ndarray, rotor_speed_radps: np.ndarray | None = None) -> None:
        """Teleport: NED position and velocity, FRD→NED quaternion (x, y, z, w), FRD body rate, and
        optionally the rotor speeds (kept as they are when None). Time is not changed."""
        x, y, z, w = (float(v) for v in quat)
        n = math.sqrt(x * x + y * y + z * z + w * w)
        self._qpos[:] = (pos_ned_m[0], -pos_ned_m[1], -pos_ned_m[2], w / n, x / n, -y / n, -z / n)
        self._qvel[:] = (vel_ned_mps[0], -vel_ned_mps[1], -vel_ned_mps[2],
                         rate_frd_radps[0], -rate_frd_radps[1], -rate_frd_radps[2])
        if rotor_speed_radps is not None:
            w0, w1, w2, w3 = (max(0.0, float(v)) for v in rotor_speed_radps)
            self._omega = (w0, w1, w2, w3)
        mujoco.mj_forward(self.model, self.data)       # kinematics for the forces
        self._apply_forces()
        mujoco.mj_forward(self.model, self.data)       # accelerations with those forces

    # --- internals ---------------------------------------------------------------------------------

    def _apply_forces(self) -> None:
        """Write thrusts and the drag wrench (body FLU) for the current rotor speeds, kinematics and wind."""
        ctrl = self._ctrl
        k0, k1, k2, k3 = self._kf_rotor
        w0, w1, w2, w3 = self._omega
        self._thrust = t = (k0 * w0 * w0, k1 * w1 * w1, k2 * w2 * w2, k3 * w3 * w3)
        ctrl[0], ctrl[1], ctrl[2], ctrl[3] = t
        vx, vy, vz, _, _, rz = self._qvel.tolist()
        wx, wy, wz = self._wind_mj
        ax, ay, az = vx - wx, vy - wy, vz - wz
        r0, r1, r2, r3, r4, r5, r6, r7, r8 = self._xmat.tolist()
        bx = r0 * ax + r3 * ay + r6 * az               # air-relative velocity, body FLU
        by = r1 * ax + r4 * ay + r7 * az
        bz = r2 * ax + r5 * ay + r8 * az
        speed_sum = w0 + w1 + w2 + w3
        k_fuselage = self._half_rho_cda * math.sqrt(bx * bx + by * by + bz * bz)
        k_perp = speed_sum * self._cd + k_fuselage     # rotor drag acts only perpendicular to the axis
        k_roll = speed_sum * self._crm
        ctrl[4] = -k_perp * bx
        ctrl[5] = -k_perp * by
        ctrl[6] = -k_fuselage * bz
        ctrl[7] = -k_roll * bx
        ctrl[8] = -k_roll * by
        ctrl[9] = -speed_sum * self._cd_yaw * rz       # rotor drag of the hubs' motion in yaw

    def _settle(self) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self._omega = (0.0,) * ROTOR_COUNT
        self._thrust = (0.0,) * ROTOR_COUNT
        self._top_frac = 1.0
        self._wind_mj = (0.0, 0.0, 0.0)
        mujoco.mj_step(m, d, nstep=round(SETTLE_S / m.opt.timestep))
        d.qvel[:] = 0.0
        d.time = 0.0
        mujoco.mj_forward(m, d)
        self._steps = 0

