"""System identification of the quadrotor model (:class:`QuadModel`) from flight logs alone.

Reads only what a real vehicle logs: motor commands, IMU (gyro, specific force, body FRD) and the
estimator's velocity and attitude — never ``truth_*``. Airborne samples only; wind-free flights.

What the data can tell, and what must be given (:class:`KnownFigures`):

* **Thrust.** ``f_z = −(k_f ω_max² / m) Σ ũᵢ² + b_z`` (ũ the command through the motor lag): only the
  mass-normalised coefficient ``K = k_f ω_max² / m`` is observable from the accelerometer; ``k_f``
  follows from a given mass and top rotor speed.
* **Motor lag.** First-order on rotor speed with spin-up / spin-down constants and a whole-step
  transport delay, fitted by nonlinear least squares (scipy) on the specific force and the
  angular acceleration together, the linear coefficients solved inside (variable projection).
* **Inertia and k_m.** Euler's equations divided by mass, with ``J = I / m``:
  ``l K (ũ₃² − ũ₁²) = J_x α_x + (J_z − J_y) ω_y ω_z + …``. The roll/pitch torques fix ``J_x, J_y``
  against the known arm; yaw alone gives only ``J_z / k_m`` (``k_m K Σ±ũ² = J_z α_z + (J_y − J_x) ω_x ω_y``),
  so ``J_z`` comes from the gyroscopic coupling terms and then ``k_m`` from yaw (with the rotors' yaw
  damping ``c_d l² Σω ω_z`` fitted beside it). Angular acceleration is
  the differenced gyro; both sides of every equation pass the same zero-phase low-pass filter.
* **Drag.** ``f_xy = −(c_d ω_max / m) Σ ũᵢ v⊥ − (½ρC_dA / m) |v| v⊥ + b_xy`` on the estimate's
  air-relative (= ground, no wind) body velocity: ``c_d`` given mass and top speed. The rotors' rolling
  moment ``−c_rm Σω v⊥`` is fitted with the roll/pitch equations; it and the fuselage drag have no
  field in :class:`QuadModel` and are reported beside it.

The fitting functions take plain numpy arrays (:class:`SysidData`), so a flight log folder, a dataset
file or a real vehicle's telemetry all feed them the same way.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import butter, sosfiltfilt
from scipy.spatial.transform import Rotation

from flightstack.learning.quad_model import QuadModel

ROTORS = 4
MAX_DELAY_STEPS = 3              # transport delays tried between a command's row and the IMU's response
FILTER_HZ = 25.0                 # zero-phase low-pass on both sides of the rotational equations
EDGE_S = 1.0                     # airborne samples this close to takeoff / touchdown are left out
MIN_HEIGHT_M = 0.5               # ... and those below this height above the first sample (ground contact)
JACKKNIFE_BLOCKS = 10            # time blocks per flight for the spread of the linear figures

GYRO_COLUMNS = [f"imu_gyro_{a}_radps" for a in "xyz"]
ACCEL_COLUMNS = [f"imu_accel_{a}_mps2" for a in "xyz"]
VEL_COLUMNS = [f"est_vel_{a}_mps" for a in "ned"]
QUAT_COLUMNS = [f"est_q{a}" for a in "xyzw"]
MOTOR_COLUMNS = [f"motor_{i}" for i in range(ROTORS)]
FLAG_COLUMNS = ["armed", "landed", "est_pos_d_m"]


class SysidError(ValueError):
    """Data that identification cannot use (missing columns, too little airborne flight)."""


@dataclass(frozen=True)
class SysidData:
    """One flight's columns for identification, one row per control step (``dt_s``)."""
    dt_s: float
    motor: np.ndarray               # (n, 4) commands, 0..1 of top rotor speed
    gyro_frd_radps: np.ndarray      # (n, 3)
    accel_frd_mps2: np.ndarray      # (n, 3) specific force
    vel_ned_mps: np.ndarray         # (n, 3) estimate
    quat: np.ndarray                # (n, 4) estimate, scalar-last FRD→NED
    airborne: np.ndarray            # (n,) bool: rows used in the fit

    @classmethod
    def from_columns(cls, column: Callable[[str], np.ndarray], dt_s: float) -> "SysidData":
        """From any ``column(name) -> array`` (a flight log's or a dataset slice's)."""
        try:
            cols = {name: np.asarray(column(name), float) for name in
                    GYRO_COLUMNS + ACCEL_COLUMNS + VEL_COLUMNS + QUAT_COLUMNS + MOTOR_COLUMNS + FLAG_COLUMNS}
        except KeyError as exc:
            raise SysidError(f"missing column {exc}") from None

        def stack(names: list[str]) -> np.ndarray:
            return np.stack([cols[n] for n in names], axis=1)
        motor = np.nan_to_num(stack(MOTOR_COLUMNS), nan=0.0)
        sensors = np.concatenate([stack(GYRO_COLUMNS), stack(ACCEL_COLUMNS), stack(VEL_COLUMNS),
                                  stack(QUAT_COLUMNS)], axis=1)
        down_m = cols["est_pos_d_m"]
        known_down = down_m[np.isfinite(down_m)]
        if not known_down.size:
            raise SysidError("no estimated position in the log")
        with np.errstate(invalid="ignore"):
            height_m = known_down[0] - down_m                 # above where the estimate started (the ground)
        flying = (cols["armed"] > 0.5) & (cols["landed"] < 0.5) & np.all(np.isfinite(sensors), axis=1)
        airborne = _erode(flying, round(EDGE_S / dt_s)) & (height_m > MIN_HEIGHT_M)
        sensors = np.nan_to_num(sensors)
        sensors[np.linalg.norm(sensors[:, 9:13], axis=1) < 0.5, 9:13] = (0.0, 0.0, 0.0, 1.0)  # no attitude yet
        return cls(dt_s, motor, sensors[:, 0:3], sensors[:, 3:6], sensors[:, 6:9], sensors[:, 9:13], airborne)


@dataclass(frozen=True)
class KnownFigures:
    """What the logs cannot tell and identification takes as given (weighed, measured, from the spec)."""
    mass_kg: float
    arm_length_m: float
    max_rotor_speed_radps: float


@dataclass(frozen=True)
class Identification:
    """Identified figures; the mass-normalised ones are what the data determine."""
    thrust_to_mass_mps2: float          # K = k_f ω_max² / m, per rotor at full command
    motor_tau_up_s: float
    motor_tau_down_s: float
    delay_s: float                      # command row → IMU response row
    inertia_per_mass_m2: tuple[float, float, float]    # J = I / m (given the arm length)
    moment_coeff_m: float               # k_m
    rotor_drag_per_mass_1pm: float      # c_d ω_max / m, per unit Σũ and m/s
    fuselage_drag_per_mass_1pm: float   # ½ρC_dA / m
    rolling_moment_per_mass: float      # c_rm ω_max / m: rotor rolling moment per unit Σũ and m/s, over mass
    accel_bias_frd_mps2: tuple[tuple[float, float, float], ...]   # accelerometer bias, per flight
    known: KnownFigures
    rms_accel_z_mps2: float             # fit residuals: specific force z,
    rms_angular_per_mass: float         # torque over mass (N m/kg) of Euler's equations,
    rms_accel_xy_mps2: float            # specific force x and y
    samples: int                        # airborne rows used
    rel_std_err: dict[str, float]       # 1σ / value of each identified figure: block jackknife, lag
                                        # constants from the fit's Jacobian (white residuals: a lower bound)

    def model(self) -> QuadModel:
        """The identified figures in absolute units, given the known mass, arm and top rotor speed."""
        k = self.known
        return QuadModel(
            mass_kg=k.mass_kg, inertia_kgm2=tuple(j * k.mass_kg for j in self.inertia_per_mass_m2),
            arm_length_m=k.arm_length_m,
            thrust_coeff=self.thrust_to_mass_mps2 * k.mass_kg / k.max_rotor_speed_radps ** 2,
            moment_coeff_m=self.moment_coeff_m, max_rotor_speed_radps=k.max_rotor_speed_radps,
            motor_tau_up_s=self.motor_tau_up_s, motor_tau_down_s=self.motor_tau_down_s,
            rotor_drag_coeff=self.rotor_drag_per_mass_1pm * k.mass_kg / k.max_rotor_speed_radps,
            rolling_moment_coeff=self.rolling_moment_per_mass * k.mass_kg / k.max_rotor_speed_radps,
            fuselage_drag_kgpm=self.fuselage_drag_per_mass_1pm * k.mass_kg)


# ------------------------------------------------------------------------------------------- the maths
def _erode(mask: np.ndarray, steps: int) -> np.ndarray:
    """``mask`` with ``steps`` rows taken off both ends of every run of True."""
    if steps <= 0:
        return mask.copy()
    counts = np.convolve(mask.astype(int), np.ones(2 * steps + 1, int), mode="same")
    return counts == 2 * steps + 1


def motor_lag(command: np.ndarray, tau_up_s: float, tau_down_s: float, dt_s: float) -> np.ndarray:
    """Rotor speeds (fraction of top speed) that follow ``command`` (n, k), clipped to 0..1, through the
    first-order lag with its spin-up / spin-down constants (exact for a command held over a step),
    starting at the first command. By hand: the up/down switch makes it nonlinear, so no lfilter."""
    u = np.clip(command, 0.0, 1.0)
    a_up, a_down = -math.expm1(-dt_s / tau_up_s), -math.expm1(-dt_s / tau_down_s)
    out = np.empty_like(u)
    for j in range(u.shape[1]):
        col = u[:, j].tolist()
        w = col[0]
        res = []
        for c in col:
            w += (c - w) * (a_up if c > w else a_down)
            res.append(w)
        out[:, j] = res
    return out


def _delayed(x: np.ndarray, steps: int) -> np.ndarray:
    """``x`` shifted ``steps`` rows later (row r holds x[r − steps]; the first rows repeat x[0])."""
    if steps == 0:
        return x
    return np.concatenate([np.repeat(x[:1], steps, axis=0), x[:-steps]], axis=0)


def body_velocity(quat: np.ndarray, vel_ned: np.ndarray) -> np.ndarray:
    """NED velocities (n, 3) into body FRD with scalar-last FRD→NED quaternions (n, 4)."""
    return Rotation.from_quat(quat).inv().apply(vel_ned)


def lowpass(x: np.ndarray, dt_s: float) -> np.ndarray:
    """Zero-phase second-order Butterworth at ``FILTER_HZ`` along the rows."""
    sos = butter(2, FILTER_HZ, fs=1.0 / dt_s, output="sos")
    return sosfiltfilt(sos, x, axis=0)


@dataclass(frozen=True)
class _Prepared:
    """Per-flight arrays that do not depend on the motor-lag parameters."""
    data: SysidData
    rows: np.ndarray                # airborne row indices
    block: np.ndarray               # jackknife block of each airborne row (time-ordered, equal counts)
    alpha: np.ndarray               # (n, 3) filtered angular acceleration (backward difference of gyro)
    coupling: np.ndarray            # (n, 3) filtered ω_y ω_z, ω_z ω_x, ω_x ω_y
    vel_body: np.ndarray            # (n, 3) body velocity


def _prepare(d: SysidData) -> _Prepared:
    gyro = d.gyro_frd_radps
    alpha = np.diff(gyro, axis=0, prepend=gyro[:1]) / d.dt_s     # row r: (g[r] − g[r−1]) / dt
    wx, wy, wz = gyro.T
    coupling = np.stack([wy * wz, wz * wx, wx * wy], axis=1)
    rows = np.flatnonzero(d.airborne)
    return _Prepared(d, rows, np.arange(len(rows)) * JACKKNIFE_BLOCKS // max(len(rows), 1),
                     lowpass(alpha, d.dt_s), lowpass(coupling, d.dt_s), body_velocity(d.quat, d.vel_ned_mps))


def _lagged_squares(p: _Prepared, tau_up_s: float, tau_down_s: float, delay: int) -> tuple[np.ndarray, np.ndarray]:
    """(ũ², ũ) at every row, lagged and delayed."""
    w = _delayed(motor_lag(p.data.motor, tau_up_s, tau_down_s, p.data.dt_s), delay)
    return w * w, w


def _thrust_rows(p: _Prepared, w2: np.ndarray, flight: int, flights: int) -> tuple[np.ndarray, np.ndarray]:
    """Regressors and targets of ``f_z = −K Σũ² + b_z`` (+ fuselage drag) on airborne rows; unknowns
    [K, fuselage z, b_z per flight]."""
    r = p.rows
    v = p.vel_body[r]
    a = np.zeros((len(r), 2 + flights))
    a[:, 0] = -w2[r].sum(axis=1)
    a[:, 1] = -np.linalg.norm(v, axis=1) * v[:, 2]
    a[:, 2 + flight] = 1.0
    return a, p.data.accel_frd_mps2[r, 2]


def _solve(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares coefficients and residuals of ``a θ ≈ b``."""
    theta = np.linalg.lstsq(a, b, rcond=None)[0]
    return theta, a @ theta - b


def _std_err(a: np.ndarray, residual: np.ndarray) -> np.ndarray:
    """1σ of least-squares coefficients with the residuals taken as white noise (a lower bound)."""
    dof = max(a.shape[0] - a.shape[1], 1)
    return np.sqrt(np.abs(np.diag(np.linalg.pinv(a.T @ a))) * (residual @ residual) / dof)


def _jackknife_std_err(a: np.ndarray, b: np.ndarray, block: np.ndarray) -> np.ndarray:
    """Delete-one-block jackknife 1σ of the coefficients of ``a θ ≈ b``, rows labelled by time block. Unlike
    the white-noise figure it sees correlated residuals and unmodelled effects that a weakly excited
    regressor soaks up."""
    labels = np.unique(block)
    theta = np.array([_solve(a[block != k], b[block != k])[0] for k in labels])
    return np.sqrt((len(labels) - 1) * theta.var(axis=0))


def _rotation_rows(p: _Prepared, w2: np.ndarray, w: np.ndarray, k: float,
                   arm_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Euler's equations over mass on airborne rows (roll, pitch, yaw stacked); unknowns
    [J_x, J_y, J_z, k_m, rolling moment c_rm ω_max / m, yaw damping c_d l² ω_max / m] (the rotor drag at
    the hubs, fitted so that it does not bias k_m). Forcing filtered like the angular acceleration."""
    dt = p.data.dt_s
    f = k * w2                                                # thrust per rotor over mass
    v = p.vel_body
    s = w.sum(axis=1)
    forcing = lowpass(np.stack([arm_m * (f[:, 3] - f[:, 1]), arm_m * (f[:, 0] - f[:, 2]),
                                 f[:, 0] + f[:, 2] - f[:, 1] - f[:, 3], s * v[:, 0], s * v[:, 1],
                                 s * p.data.gyro_frd_radps[:, 2]], axis=1), dt)
    r = p.rows
    al, cp, fo = p.alpha[r], p.coupling[r], forcing[r]
    n = len(r)
    a = np.zeros((3 * n, 6))
    b = np.zeros(3 * n)
    # roll: l K (ũ3² − ũ1²) = J_x α_x + (J_z − J_y) ω_y ω_z + c_rm' Σũ v_x
    a[:n, 0], a[:n, 2], a[:n, 1], a[:n, 4], b[:n] = al[:, 0], cp[:, 0], -cp[:, 0], fo[:, 3], fo[:, 0]
    # pitch: l K (ũ0² − ũ2²) = J_y α_y + (J_x − J_z) ω_z ω_x + c_rm' Σũ v_y
    a[n:2 * n, 1], a[n:2 * n, 0], a[n:2 * n, 2], a[n:2 * n, 4], b[n:2 * n] = \
        al[:, 1], cp[:, 1], -cp[:, 1], fo[:, 4], fo[:, 1]
    # yaw: 0 = J_z α_z + (J_y − J_x) ω_x ω_y − k_m K Σ±ũ² + c_d' l² Σũ ω_z
    a[2 * n:, 2], a[2 * n:, 1], a[2 * n:, 0], a[2 * n:, 3], a[2 * n:, 5] = \
        al[:, 2], cp[:, 2], -cp[:, 2], -fo[:, 2], fo[:, 5]
    return a, b


def _drag_rows(p: _Prepared, w: np.ndarray, flight: int, flights: int) -> tuple[np.ndarray, np.ndarray]:
    """``f_xy = −C Σũ v − F |v| v + b`` on airborne rows, x and y stacked; unknowns
    [C, F, b_x, b_y per flight]."""
    r = p.rows
    v = p.vel_body[r]
    s = w[r].sum(axis=1)
    speed = np.linalg.norm(v, axis=1)
    n = len(r)
    a = np.zeros((2 * n, 2 + 2 * flights))
    for axis in (0, 1):
        rows = slice(axis * n, (axis + 1) * n)
        a[rows, 0] = -s * v[:, axis]
        a[rows, 1] = -speed * v[:, axis]
        a[rows, 2 + 2 * flight + axis] = 1.0
    b = np.concatenate([p.data.accel_frd_mps2[r, 0], p.data.accel_frd_mps2[r, 1]])
    return a, b


def _stack(parts: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    return np.concatenate([a for a, _ in parts]), np.concatenate([b for _, b in parts])


def identify(flights: Sequence[SysidData], known: KnownFigures) -> Identification:
    """Fit every figure to ``flights`` (see the module docstring). Raises :class:`SysidError`."""
    if not flights:
        raise SysidError("no flights")
    prepared = [_prepare(d) for d in flights]
    samples = sum(len(p.rows) for p in prepared)
    if samples < round(5.0 / flights[0].dt_s):
        raise SysidError(f"only {samples} airborne samples: need at least 5 s of flight")
    nf = len(prepared)

    def fit(log_tau: np.ndarray, delay: int):
        """For given lag constants and delay: the linear fits (matrix, targets, coefficients, residuals)
        of thrust and rotation, and the lagged commands."""
        tau_up, tau_down = np.exp(log_tau)
        lagged = [_lagged_squares(p, tau_up, tau_down, delay) for p in prepared]
        a, b = _stack([_thrust_rows(p, w2, i, nf) for i, (p, (w2, _)) in enumerate(zip(prepared, lagged))])
        thrust = (a, b, *_solve(a, b))
        a, b = _stack([_rotation_rows(p, w2, w, thrust[2][0], known.arm_length_m)
                       for p, (w2, w) in zip(prepared, lagged)])
        return thrust, (a, b, *_solve(a, b)), lagged

    def residuals(log_tau: np.ndarray, delay: int, scale: tuple[float, float]) -> np.ndarray:
        thrust, rotation, _ = fit(log_tau, delay)
        return np.concatenate([thrust[3] / scale[0], rotation[3] / scale[1]])

    start = np.log([0.02, 0.02])
    thrust, rotation, _ = fit(start, 0)
    scale = (float(np.std(thrust[3])), float(np.std(rotation[3])))   # weigh each block by its misfit at the start
    best = None
    for delay in range(MAX_DELAY_STEPS + 1):                      # until the misfit grows again
        sol = least_squares(residuals, start, args=(delay, scale), bounds=(np.log(1e-3), np.log(0.5)),
                            diff_step=1e-3, x_scale=0.1, xtol=1e-4, ftol=1e-6)
        if best is not None and sol.cost >= best[0]:
            break
        best = (sol.cost, delay, sol)
    _, delay, sol = best
    (thrust_a, thrust_b, thrust, res_z), (rot_a, rot_b, rot, res_rot), lagged = fit(sol.x, delay)
    drag_a, drag_b = _stack([_drag_rows(p, w, i, nf) for i, (p, (_, w)) in enumerate(zip(prepared, lagged))])
    drag, res_xy = _solve(drag_a, drag_b)
    tau_up, tau_down = np.exp(sol.x)
    log_tau_se = _std_err(sol.jac, sol.fun)               # relative 1σ of the time constants
    block = [p.block + i * JACKKNIFE_BLOCKS for i, p in enumerate(prepared)]
    thrust_se = _jackknife_std_err(thrust_a, thrust_b, np.concatenate(block))
    rot_se = _jackknife_std_err(rot_a, rot_b, np.concatenate([np.tile(k, 3) for k in block]))
    drag_se = _jackknife_std_err(drag_a, drag_b, np.concatenate([np.tile(k, 2) for k in block]))

    def rel(se: float, value: float) -> float:
        return float(se / abs(value)) if value else math.inf
    rel_std_err = {"thrust_to_mass_mps2": rel(thrust_se[0], thrust[0]),
                   "motor_tau_up_s": float(log_tau_se[0]), "motor_tau_down_s": float(log_tau_se[1]),
                   "inertia_xx": rel(rot_se[0], rot[0]), "inertia_yy": rel(rot_se[1], rot[1]),
                   "inertia_zz": rel(rot_se[2], rot[2]), "moment_coeff_m": rel(rot_se[3], rot[3]),
                   "rotor_drag": rel(drag_se[0], drag[0]), "fuselage_drag": rel(drag_se[1], drag[1]),
                   "rolling_moment": rel(rot_se[4], rot[4])}

    def rms(r: np.ndarray) -> float:
        return float(np.sqrt(np.mean(r * r)))
    return Identification(
        thrust_to_mass_mps2=float(thrust[0]), motor_tau_up_s=float(tau_up), motor_tau_down_s=float(tau_down),
        delay_s=delay * flights[0].dt_s, inertia_per_mass_m2=tuple(float(v) for v in rot[:3]),
        moment_coeff_m=float(rot[3]), rotor_drag_per_mass_1pm=float(drag[0]),
        fuselage_drag_per_mass_1pm=float(drag[1]), rolling_moment_per_mass=float(rot[4]),
        accel_bias_frd_mps2=tuple((float(drag[2 + 2 * i]), float(drag[3 + 2 * i]), float(thrust[2 + i]))
                                  for i in range(nf)), known=known,
        rms_accel_z_mps2=rms(res_z), rms_angular_per_mass=rms(res_rot), rms_accel_xy_mps2=rms(res_xy),
        samples=samples, rel_std_err=rel_std_err)
