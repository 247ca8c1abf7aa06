"""Reference frames, quaternions and geodetic helpers — the one place conventions are defined.

Conventions used everywhere in flightstack and sitl:

* World frame: **NED** (x north, y east, z down), origin at the home position, metres.
* Body frame: **FRD** (x forward, y right, z down), origin at the centre of mass.
* Quaternions: **scalar-last** ``[x, y, z, w]`` (scipy's order), the rotation that takes a vector in
  body FRD coordinates to world NED coordinates: ``v_ned = R(q) @ v_frd``. MAVLink's scalar-first order is
  converted at the MAVLink edge only (:func:`quat_to_wxyz`).
* Euler angles: aerospace Z-Y-X sequence (yaw, then pitch, then roll), radians in the core.
* Time: integer microseconds of sim (or boot) time, ``t_us``.

The quaternion maths is written out for 3- and 4-vectors by hand rather than through
``scipy.spatial.transform.Rotation`` because it runs inside the 400 Hz loop, where building a Rotation
object costs more than the whole arithmetic; scipy is the reference the unit tests compare against.
"""

from __future__ import annotations

import math

import numpy as np

GRAVITY_MPS2 = 9.80665
WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3

Vec3 = np.ndarray
Quat = np.ndarray


def quat_identity() -> Quat:
    return np.array([0.0, 0.0, 0.0, 1.0])


def quat_multiply(a: Quat, b: Quat) -> Quat:
    """Hamilton product ``a ⊗ b`` (apply ``b`` first, then ``a``)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ])


def quat_conjugate(q: Quat) -> Quat:
    return np.array([-q[0], -q[1], -q[2], q[3]])


def quat_normalize(q: Quat) -> Quat:
    return q / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])


def quat_to_dcm(q: Quat) -> np.ndarray:
    """Rotation matrix R with ``v_ned = R @ v_frd``."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def quat_rotate(q: Quat, v_frd: Vec3) -> Vec3:
    """Body FRD vector → world NED."""
    return quat_to_dcm(q) @ v_frd


def quat_rotate_inverse(q: Quat, v_ned: Vec3) -> Vec3:
    """World NED vector → body FRD."""
    return quat_to_dcm(q).T @ v_ned


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quat:
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return np.array([
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ])


def quat_tilt_rad(q: Quat) -> float:
    """Angle between the body's down axis and the world's: the tilt from level, heading ignored."""
    x, y = float(q[0]), float(q[1])
    return math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y))))


def quat_to_euler(q: Quat) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians, Z-Y-X sequence."""
    x, y, z, w = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def quat_to_rotvec(q: Quat) -> Vec3:
    """Rotation vector (axis × angle) of the shortest rotation equivalent to ``q``."""
    if q[3] < 0:
        q = -q
    s = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2)
    if s < 1e-12:
        return 2.0 * q[:3]
    angle = 2.0 * math.atan2(s, q[3])
    return q[:3] * (angle / s)


def quat_to_wxyz(q: Quat) -> tuple[float, float, float, float]:
    """MAVLink order (w, x, y, z)."""
    return float(q[3]), float(q[0]), float(q[1]), float(q[2])


def wrap_pi(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2 * math.pi) - math.pi


def earth_radii_m(lat_deg: float) -> tuple[float, float]:
    """(meridian, prime-vertical) radii of curvature of WGS-84 at a latitude."""
    s = math.sin(math.radians(lat_deg))
    d = 1.0 - WGS84_E2 * s * s
    return WGS84_A_M * (1 - WGS84_E2) / d ** 1.5, WGS84_A_M / math.sqrt(d)


def geodetic_to_ned(lat_deg: float, lon_deg: float, alt_m: float,
                    home: tuple[float, float, float]) -> Vec3:
    """Local-tangent-plane NED position of a geodetic point relative to ``home`` (lat, lon, alt AMSL).

    Flat-earth linearisation around home, exact enough over the few kilometres a SITL flight covers.
    """
    lat0, lon0, alt0 = home
    rm, rn = earth_radii_m(lat0)
    north = math.radians(lat_deg - lat0) * (rm + alt0)
    east = math.radians(lon_deg - lon0) * (rn + alt0) * math.cos(math.radians(lat0))
    return np.array([north, east, alt0 - alt_m])


def ned_to_geodetic(pos_ned_m: Vec3, home: tuple[float, float, float]) -> tuple[float, float, float]:
    """Inverse of :func:`geodetic_to_ned`: (lat_deg, lon_deg, alt_m AMSL)."""
    lat0, lon0, alt0 = home
    rm, rn = earth_radii_m(lat0)
    lat = lat0 + math.degrees(pos_ned_m[0] / (rm + alt0))
    lon = lon0 + math.degrees(pos_ned_m[1] / ((rn + alt0) * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - float(pos_ned_m[2])


def quat_from_dcm(r: np.ndarray) -> Quat:
    """Quaternion of a rotation matrix (Shepperd's method, numerically safe for every rotation)."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s]
    return quat_normalize(np.array(q))
