"""Generate the plane's JSBSim aerodynamics (``models/plane/aero_strip.xml``) from its strip-theory geometry.

``python -m sitl.aero.generate_jsbsim [--wing-span-m 2.0] [--out PATH]`` evaluates
:mod:`sitl.aero.strip_theory` on :func:`plane_surfaces` and writes a JSBSim ``<aerodynamics>`` section
(loadable on its own through ``<aerodynamics file="aero_strip"/>`` in the aircraft file) in **body axes**
(JSBSim X, Y, Z = FRD, ROLL/PITCH/YAW about the aero reference point, which must be the CG):

* static ``CX, CY, CZ, Cl, Cm, Cn`` over α −180..180° and β −90..90° (2-D tables, dense near zero);
* rate terms: per α, the derivatives with respect to ``p b/2V, q c/2V, r b/2V`` (1-D tables);
* controls: per α and deflection, the increments ``ΔC(α, δ)`` of aileron, elevator and rudder (2-D tables;
  + deflection = + body moment, flightstack's convention, as ``fcs/*-rad`` in plane.xml).

Coefficients are referred to the wing (area, span, chord) given as fixed values in the file, so the file
does not depend on plane.xml's ``<metrics>``. Geometry and the reasons for each figure: sitl/aero/README.md.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from sitl.aero.strip_theory import (ControlSurface, Reference, Section, Strips, Surface, body_velocity_mps,
                                    build_strips, coefficients, forces_moments)

FT_M = 0.3048
DEFAULT_OUT = Path(__file__).resolve().parents[2] / "models" / "plane" / "aero_strip.xml"
COEFFS = ("CX", "CY", "CZ", "Cl", "Cm", "Cn")
AXES = ("X", "Y", "Z", "ROLL", "PITCH", "YAW")
CONTROL_PROPERTY = {"aileron": "fcs/aileron-rad", "elevator": "fcs/elevator-rad", "rudder": "fcs/rudder-rad"}
RATE_PROPERTY = {"p": "velocities/p-aero-rad_sec", "q": "velocities/q-aero-rad_sec", "r": "velocities/r-aero-rad_sec"}

# grids: dense where the aircraft flies, coarse past stall
ALPHA_DEG = np.unique(np.concatenate([np.arange(-180, -30, 10), np.arange(-30, -20, 2), np.arange(-20, 21, 1),
                                      np.arange(22, 31, 2), np.arange(40, 181, 10)])).astype(float)
BETA_DEG = np.array([-90, -60, -40, -30, -20, -15, -10, -6, -3, 0, 3, 6, 10, 15, 20, 30, 40, 60, 90], float)
DEFLECTION_DEG = np.array([-25, -15, -8, -3, 0, 3, 8, 15, 25], float)
EVAL_AIRSPEED_MPS = 20.0       # coefficients are speed-independent (no Reynolds effects); any speed will do
RATE_STEP = 0.01               # nondimensional rate step of the central differences


def _r(value: float, digits: int) -> float:
    """``value`` as printed to ``digits`` decimals, a negative zero made positive: a table entry of −1e-12
    (summation order differs between numpy builds) prints as 0.000000 wherever it is generated."""
    return round(float(value), digits) + 0.0


def helmbold_slope_per_rad(aspect_ratio: float) -> float:
    """Lifting-line (Helmbold) lift-curve slope of a finite surface, from a 2π section."""
    return 2.0 * math.pi * aspect_ratio / (2.0 + math.sqrt(aspect_ratio ** 2 + 4.0))


@dataclass(frozen=True)
class PlaneGeometry:
    """The plane's lifting surfaces; positions from the CG (FRD). Figures: sitl/aero/README.md."""

    wing_span_m: float = 2.0
    wing_chord_m: float = 0.20
    wing_le_x_m: float = 0.046          # wing leading edge ahead of the CG: CG at 23 % chord
    wing_dihedral_deg: float = 5.0
    wing_alpha_zero_lift_deg: float = -2.7   # cambered section: CL0 ≈ 0.23
    wing_cm0: float = -0.05
    wing_stall_deg: float = 14.5        # section stall, from zero lift: CLmax ≈ 1.1 near 10°
    htail_span_m: float = 0.60
    htail_chord_m: float = 0.10         # 0.060 m², plane.xml's htailarea
    htail_incidence_deg: float = -1.3
    vtail_span_m: float = 0.21
    vtail_chord_m: float = 0.12
    tail_arm_m: float = 0.75            # CG to the tail surfaces' quarter chord (plane.xml's tail arms)
    section_cd0: float = 0.015
    fuselage_cd0: float = 0.012         # fuselage and gear, referred to the wing
    fuselage_nose_x_m: float = 0.35     # nose ahead of the CG (plane.xml's structural frame: CG at 0.35)
    fuselage_width_m: float = 0.10      # pod cross-section behind the nose
    fuselage_height_m: float = 0.12
    fuselage_nose_length_m: float = 0.24   # body strips from the nose: force at their quarter chord
    fuselage_side_interference: float = 1.3   # DATCOM K_i on the body's CY_β, high wing
    fuselage_crossflow_cd: float = 0.72       # η·c_dc (Allen & Perkins: 0.6 × 1.2) past the body's "stall"
    oswald: float = 0.9


def slender_body_slope_per_rad(cross_section_m2: float, strip_area_m2: float) -> float:
    """Section slope that gives a body strip set of ``strip_area_m2`` the slender-body (Munk) normal force
    ``2 q S₀ α`` of a nose growing to the cross-section ``S₀``."""
    return 2.0 * cross_section_m2 / strip_area_m2


def fuselage_surfaces(g: PlaneGeometry) -> list[Surface]:
    """The fuselage as two slender-body strip sets over its nose (side view and plan view, no flaps).

    Slender-body theory puts a body's normal force ``2 q S₀ α`` where its cross-section grows (the nose)
    and none on the parallel pod; the strips' quarter chord is that force's station, so the body's
    destabilising yaw and pitch (the Munk moment) follow. Side force × DATCOM's wing-body interference
    ``K_i``; past 20° the strips blend into Allen & Perkins' crossflow drag. Profile drag: ``fuselage_cd0``.
    """
    cross_section_m2 = math.pi / 4.0 * g.fuselage_width_m * g.fuselage_height_m
    x_m, c_m = g.fuselage_nose_x_m, g.fuselage_nose_length_m

    def section(span_m: float, factor: float) -> Section:
        return Section(factor * slender_body_slope_per_rad(cross_section_m2, span_m * c_m),
                       alpha_stall_rad=math.radians(20.0), cd90=g.fuselage_crossflow_cd)

    return [
        Surface("fuselage_side", g.fuselage_height_m, c_m, root_le_m=(x_m, 0.0, g.fuselage_height_m / 2),
                vertical=True, n_strips=4, section=section(g.fuselage_height_m, g.fuselage_side_interference)),
        Surface("fuselage_plan", g.fuselage_width_m, c_m, root_le_m=(x_m, 0.0, 0.0), n_strips=2,
                section=section(g.fuselage_width_m, 1.0)),
    ]


def plane_surfaces(g: PlaneGeometry = PlaneGeometry()) -> list[Surface]:
    """Wing (ailerons on 50–95 % semispan, 25 % chord), tailplane (elevator 30 % chord), fin (rudder 30 %),
    fuselage (:func:`fuselage_surfaces`)."""
    wing_ar = g.wing_span_m / g.wing_chord_m
    htail_ar = g.htail_span_m / g.htail_chord_m
    vtail_ar = 2.0 * g.vtail_span_m / g.vtail_chord_m      # the fuselage mirrors the fin
    wing_sec = Section(helmbold_slope_per_rad(wing_ar), math.radians(g.wing_alpha_zero_lift_deg),
                       math.radians(g.wing_stall_deg), cd0=g.section_cd0, cm0=g.wing_cm0)
    tail_x_m = -g.tail_arm_m
    htail_sec = Section(helmbold_slope_per_rad(htail_ar), alpha_stall_rad=math.radians(14.0), cd0=g.section_cd0)
    vtail_sec = Section(helmbold_slope_per_rad(vtail_ar), alpha_stall_rad=math.radians(16.0), cd0=g.section_cd0)
    return [
        Surface("wing", g.wing_span_m, g.wing_chord_m, dihedral_rad=math.radians(g.wing_dihedral_deg),
                root_le_m=(g.wing_le_x_m, 0.0, -0.03), n_strips=24, section=wing_sec, oswald=g.oswald,
                controls=(ControlSurface("aileron", 0.50, 0.95, 0.25, -1.0, 1.0),)),
        Surface("htail", g.htail_span_m, g.htail_chord_m, incidence_rad=math.radians(g.htail_incidence_deg),
                root_le_m=(tail_x_m + g.htail_chord_m / 4, 0.0, 0.0), n_strips=8, oswald=g.oswald, section=htail_sec,
                controls=(ControlSurface("elevator", 0.0, 1.0, 0.30, -1.0, -1.0),)),
        Surface("vtail", g.vtail_span_m, g.vtail_chord_m, root_le_m=(tail_x_m + g.vtail_chord_m / 4, 0.0, -0.03),
                vertical=True, n_strips=6, oswald=g.oswald, section=vtail_sec,
                controls=(ControlSurface("rudder", 0.0, 1.0, 0.30, 1.0, 1.0),)),
        *fuselage_surfaces(g),
    ]


def wing_reference(g: PlaneGeometry) -> Reference:
    return Reference(g.wing_span_m * g.wing_chord_m, g.wing_span_m, g.wing_chord_m)


def aircraft_coefficients(strips: Strips, ref: Reference, alpha_rad: np.ndarray, beta_rad: np.ndarray,
                          rates: np.ndarray | None = None, deflection_rad: np.ndarray | None = None,
                          fuselage_cd0: float = 0.0) -> np.ndarray:
    """``[CX, CY, CZ, Cl, Cm, Cn]`` (..., 6) of the whole aircraft; ``rates`` nondimensional ``p̂, q̂, r̂``."""
    v_mps = body_velocity_mps(EVAL_AIRSPEED_MPS, alpha_rad, beta_rad)
    omega = None
    if rates is not None:
        omega = np.asarray(rates, float) * (2.0 * EVAL_AIRSPEED_MPS / np.array([ref.span_m, ref.chord_m, ref.span_m]))
    force, moment = forces_moments(strips, v_mps, omega, deflection_rad)
    c = coefficients(force, moment, EVAL_AIRSPEED_MPS, ref)
    c[..., :3] -= fuselage_cd0 * v_mps / EVAL_AIRSPEED_MPS       # body drag along the air-relative velocity
    return c


@dataclass(frozen=True)
class AeroTables:
    ref: Reference
    alpha_rad: np.ndarray
    beta_rad: np.ndarray
    deflection_rad: np.ndarray
    static: np.ndarray                  # (n_alpha, n_beta, 6)
    rate: dict[str, np.ndarray]         # "p"/"q"/"r" -> (n_alpha, 6), per unit nondimensional rate
    control: dict[str, np.ndarray]      # control -> (n_alpha, n_deflection, 6) increments


def build_tables(g: PlaneGeometry = PlaneGeometry()) -> AeroTables:
    strips = build_strips(plane_surfaces(g))
    ref = wing_reference(g)
    alpha = np.radians(ALPHA_DEG)
    beta = np.radians(BETA_DEG)
    defl = np.radians(DEFLECTION_DEG)
    a2, b2 = np.meshgrid(alpha, beta, indexing="ij")
    static = aircraft_coefficients(strips, ref, a2, b2, fuselage_cd0=g.fuselage_cd0)
    rate = {}
    for i, name in enumerate("pqr"):
        step = np.zeros(3)
        step[i] = RATE_STEP
        hi = aircraft_coefficients(strips, ref, alpha, 0.0 * alpha, np.tile(step, (alpha.size, 1)))
        lo = aircraft_coefficients(strips, ref, alpha, 0.0 * alpha, np.tile(-step, (alpha.size, 1)))
        rate[name] = (hi - lo) / (2.0 * RATE_STEP)
    control = {}
    base = aircraft_coefficients(strips, ref, alpha, 0.0 * alpha)
    a_d, _ = np.meshgrid(alpha, defl, indexing="ij")
    for i, name in enumerate(strips.control_names):
        d = np.zeros(a_d.shape + (len(strips.control_names),))
        d[..., i] = defl[None, :]
        control[name] = aircraft_coefficients(strips, ref, a_d, 0.0 * a_d, None, d) - base[:, None, :]
    return AeroTables(ref, alpha, beta, defl, static, rate, control)


def _table_1d(var: str, x: np.ndarray, y: np.ndarray, indent: str) -> str:
    rows = "\n".join(f"{indent}    {_r(xi, 5):10.5f} {_r(yi, 6):12.6f}" for xi, yi in zip(x, y))
    return (f"{indent}<table>\n{indent}  <independentVar lookup=\"row\"> {var} </independentVar>\n"
            f"{indent}  <tableData>\n{rows}\n{indent}  </tableData>\n{indent}</table>")


def _table_2d(row_var: str, col_var: str, rows: np.ndarray, cols: np.ndarray, z: np.ndarray, indent: str) -> str:
    head = f"{indent}    {'':10s} " + " ".join(f"{_r(c, 5):10.5f}" for c in cols)
    body = "\n".join(f"{indent}    {_r(r, 5):10.5f} " + " ".join(f"{_r(v, 6):10.6f}" for v in zr)
                     for r, zr in zip(rows, z))
    return (f"{indent}<table>\n{indent}  <independentVar lookup=\"row\"> {row_var} </independentVar>\n"
            f"{indent}  <independentVar lookup=\"column\"> {col_var} </independentVar>\n"
            f"{indent}  <tableData>\n{head}\n{body}\n{indent}  </tableData>\n{indent}</table>")


def _function(name: str, description: str, factors: Sequence[str], constant: float, table: str) -> str:
    props = "".join(f" <property> {p} </property>" for p in factors)
    return (f"    <function name=\"{name}\">\n      <description> {description} </description>\n"
            f"      <product>\n       {props} <value> {constant:.6f} </value>\n{table}\n      </product>\n"
            f"    </function>")


def aerodynamics_xml(t: AeroTables, g: PlaneGeometry) -> str:
    """The JSBSim ``<aerodynamics>`` document for ``t``."""
    s_sqft = t.ref.area_m2 / FT_M ** 2
    length_ft = {"CX": 1.0, "CY": 1.0, "CZ": 1.0, "Cl": t.ref.span_m / FT_M, "Cm": t.ref.chord_m / FT_M,
                 "Cn": t.ref.span_m / FT_M}
    kind = {"CX": "force", "CY": "force", "CZ": "force", "Cl": "moment", "Cm": "moment", "Cn": "moment"}
    ind = "        "
    axes = []
    for k, (coef, axis) in enumerate(zip(COEFFS, AXES)):
        static = _table_2d("aero/alpha-rad", "aero/beta-rad", t.alpha_rad, t.beta_rad, t.static[..., k], ind)
        funcs = [_function(f"aero/{kind[coef]}/{coef}-static", f"{coef}(alpha, beta)", ["aero/qbar-psf"],
                           s_sqft * length_ft[coef], static)]
        for rate, table in t.rate.items():
            if np.abs(table[:, k]).max() < 1e-6:
                continue
            scale = "aero/ci2vel" if rate == "q" else "aero/bi2vel"
            funcs.append(_function(f"aero/{kind[coef]}/{coef}-{rate}", f"d{coef}/d({rate} hat)(alpha)",
                                   ["aero/qbar-psf", scale, RATE_PROPERTY[rate]], s_sqft * length_ft[coef],
                                   _table_1d("aero/alpha-rad", t.alpha_rad, table[:, k], ind)))
        for ctl, table in t.control.items():
            if np.abs(table[..., k]).max() < 1e-6:
                continue
            funcs.append(_function(f"aero/{kind[coef]}/{coef}-{ctl}", f"delta {coef}(alpha, {ctl})",
                                   ["aero/qbar-psf"], s_sqft * length_ft[coef],
                                   _table_2d("aero/alpha-rad", CONTROL_PROPERTY[ctl], t.alpha_rad, t.deflection_rad,
                                             table[..., k], ind)))
        axes.append(f"  <axis name=\"{axis}\">\n" + "\n".join(funcs) + "\n  </axis>")
    return ("<?xml version=\"1.0\"?>\n"
            "<!-- GENERATED by `python -m sitl.aero.generate_jsbsim` from the strip-theory model of the plane's\n"
            f"     geometry ({g}).\n"
            "     Do not edit: change the geometry and regenerate. Body axes (FRD), moments about the CG (= AERORP).\n"
            f"     Reference: S {t.ref.area_m2:.4f} m2, b {t.ref.span_m:.4f} m, c {t.ref.chord_m:.4f} m. -->\n"
            "<aerodynamics>\n" + "\n".join(axes) + "\n</aerodynamics>\n")


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--wing-span-m", type=float, default=PlaneGeometry.wing_span_m)
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    g = PlaneGeometry(wing_span_m=args.wing_span_m)
    args.out.write_text(aerodynamics_xml(build_tables(g), g))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
