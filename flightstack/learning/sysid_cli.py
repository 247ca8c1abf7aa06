"""``flightstack sysid``: identify the quadrotor model from flight logs or a dataset and print each figure
beside a reference model's (the MJCF's, passed in by the CLI front end) with the error in percent.

Kept apart from :mod:`flightstack.learning.sysid` so that the command's reading of sources and printing
stay out of the fitting maths; numpy, scipy and the fit load only when the command runs.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

    from flightstack.learning.quad_model import QuadModel
    from flightstack.learning.sysid import Identification, SysidData

FLIGHT_FILE = "flight.arrow"
ARM_PARAM = "FRAME_ARM_M"            # the vehicle's parameter table has the arm length (not the mass)


def read_sources(paths: list[Path]) -> tuple[list["SysidData"], list[dict], list[str]]:
    """Flights from each path: a flightstack log folder, a folder of log folders, or a dataset file.
    Returns the flights, each one's run metadata and name. Raises ValueError (SysidError, FlightLogError,
    DatasetError) naming the source."""
    import numpy as np

    from flightstack.learning.sysid import SysidError
    from flightstack.logs.flight_log import read_flight_log
    flights, runs, names = [], [], []
    for path in paths:
        if path.is_dir():
            folders = [path] if (path / FLIGHT_FILE).exists() else sorted(
                p for p in path.iterdir() if (p / FLIGHT_FILE).exists())
            if not folders:
                raise SysidError(f"{path}: not a flight log folder and holds none")
            for folder in folders:
                log = read_flight_log(folder)
                dt_s = (log.run["physics_dt_us"] * 1e-6 if "physics_dt_us" in log.run
                        else float(np.median(np.diff(log.column("t_s")))))
                flights.append(_flight(str(folder), log.column, dt_s))
                runs.append(log.run)
                names.append(str(folder))
        elif path.is_file():
            from flightstack.learning.dataset import load_dataset
            ds = load_dataset(path)
            for info, rows in zip(ds.flights, ds.flight_slices()):
                name = f"{path} ({info.get('source')})"
                flights.append(_flight(name, partial(_dataset_column, ds, rows), 1.0 / info["rate_hz"]))
                runs.append(info.get("run") or {})
                names.append(name)
        else:
            raise SysidError(f"{path}: no such file or folder")
    return flights, runs, names


def _dataset_column(ds, rows: slice, name: str) -> np.ndarray:
    return ds.column(name)[rows]


def _flight(name: str, column, dt_s: float) -> "SysidData":
    from flightstack.learning.sysid import SysidData, SysidError
    try:
        return SysidData.from_columns(column, dt_s)
    except SysidError as exc:
        raise SysidError(f"{name}: {exc}") from None


POORLY_DETERMINED = 0.03          # relative 1σ above which a figure is flagged as not fixed by the flights


@dataclass(frozen=True)
class Row:
    name: str
    value: float
    reference: float | None
    kind: str                     # "identified" or "given"
    rel_std_err: float | None = None

    @property
    def error_pct(self) -> float | None:
        if self.reference is None or self.reference == 0:
            return None
        return 100.0 * (self.value - self.reference) / self.reference


#: (figure, how to read it off a QuadModel, its key in Identification.rel_std_err or None when given)
FIGURES: list[tuple[str, Callable[["QuadModel"], float], str | None]] = [
    ("thrust_to_mass_mps2 (k_f w_max^2/m)", lambda m: m.thrust_to_mass_mps2, "thrust_to_mass_mps2"),
    ("thrust_coeff k_f", lambda m: m.thrust_coeff, "thrust_to_mass_mps2"),
    ("inertia_xx_kgm2", lambda m: m.inertia_kgm2[0], "inertia_xx"),
    ("inertia_yy_kgm2", lambda m: m.inertia_kgm2[1], "inertia_yy"),
    ("inertia_zz_kgm2", lambda m: m.inertia_kgm2[2], "inertia_zz"),
    ("moment_coeff_m k_m", lambda m: m.moment_coeff_m, "moment_coeff_m"),
    ("inertia_zz / k_m (yaw alone)", lambda m: m.inertia_kgm2[2] / m.moment_coeff_m, None),
    ("motor_tau_up_s", lambda m: m.motor_tau_up_s, "motor_tau_up_s"),
    ("motor_tau_down_s", lambda m: m.motor_tau_down_s, "motor_tau_down_s"),
    ("rotor_drag_coeff c_d", lambda m: m.rotor_drag_coeff, "rotor_drag"),
    ("fuselage_drag_kgpm (rho CdA/2)", lambda m: m.fuselage_drag_kgpm, "fuselage_drag"),
    ("rolling_moment_coeff c_rm", lambda m: m.rolling_moment_coeff, "rolling_moment"),
    ("mass_kg", lambda m: m.mass_kg, None),
    ("arm_length_m", lambda m: m.arm_length_m, None),
    ("max_rotor_speed_radps", lambda m: m.max_rotor_speed_radps, None),
]
GIVEN = ("mass_kg", "arm_length_m", "max_rotor_speed_radps")


def comparison_rows(ident: "Identification", reference: "QuadModel | None") -> list[Row]:
    """Each figure beside the reference's (when given), then the identified command delay."""
    model = ident.model()
    rows = [Row(name, get(model), None if reference is None else get(reference),
                "given" if name in GIVEN else "identified", ident.rel_std_err.get(key) if key else None)
            for name, get, key in FIGURES]
    at = [r.name for r in rows].index("mass_kg")
    rows.insert(at, Row("delay_s", ident.delay_s, None, "identified"))
    return rows


def format_table(rows: list[Row], ref_name: str) -> str:
    lines = [f"{'figure':36s} {'value':>11s} {'1σ':>7s} {ref_name:>11s} {'error':>8s}"]
    for r in rows:
        se = "" if r.rel_std_err is None else f"{100 * r.rel_std_err:6.2f}%"
        ref = "" if r.reference is None else f"{r.reference:11.5g}"
        err = "" if r.error_pct is None else f"{r.error_pct:+7.1f}%"
        note = "  (given)" if r.kind == "given" else ""
        if r.rel_std_err is not None and r.rel_std_err > POORLY_DETERMINED:
            note = "  poorly determined by these flights"
        lines.append(f"{r.name:36s} {r.value:11.5g} {se:>7s} {ref:>11s} {err:>8s}{note}")
    return "\n".join(lines)


def _known(args: argparse.Namespace, runs: list[dict], reference: "QuadModel | None"):
    """The given figures: options first, then the log's parameter table (arm only), then the reference."""
    from flightstack.learning.sysid import KnownFigures, SysidError
    arm = args.arm_m
    if arm is None:
        arm = next((run["params"][ARM_PARAM] for run in runs if ARM_PARAM in run.get("params", {})), None)
    values = {"mass_kg": args.mass_kg, "arm_length_m": arm, "max_rotor_speed_radps": args.max_rotor_speed_radps}
    for name, value in list(values.items()):
        if value is None:
            if reference is None:
                raise SysidError(f"{name} must be given (no reference model to take it from)")
            values[name] = value = getattr(reference, name)
        if not (math.isfinite(value) and value > 0):
            raise SysidError(f"{name} must be a positive number, got {value}")
    return KnownFigures(**values)


def run_sysid(args: argparse.Namespace, reference: "QuadModel | None" = None, ref_name: str = "MJCF") -> int:
    """Identify, print the table (beside ``reference`` when given), optionally write JSON. 0 ok, 2 bad input."""
    from flightstack.learning.sysid import identify
    try:
        flights, runs, names = read_sources(args.sources)
        known = _known(args, runs, reference)
        ident = identify(flights, known)
    except (ValueError, OSError) as exc:
        print(f"flightstack sysid: {exc}", file=sys.stderr)
        return 2
    for name, run in zip(names, runs):
        if any((run.get("wind") or {}).get(k, 0.0) > 0.0 for k in ("speed_mps", "gust_mps")):
            print(f"flightstack sysid: warning: {name} was flown in wind; drag is fitted to the ground "
                  "velocity as if the air were still", file=sys.stderr)
    rows = comparison_rows(ident, reference)
    print(f"{len(flights)} flights, {ident.samples} airborne samples; fit residual RMS: specific force z "
          f"{ident.rms_accel_z_mps2:.3g} m/s², xy {ident.rms_accel_xy_mps2:.3g} m/s², torque/mass "
          f"{ident.rms_angular_per_mass:.3g} N m/kg")
    print(format_table(rows, ref_name))
    if args.json is not None:
        doc = {"model": json.loads(ident.model().to_json()), "identification": asdict(ident),
               "reference": json.loads(reference.to_json()) if reference is not None else None,
               "figures": [asdict(r) | {"error_pct": r.error_pct} for r in rows],
               "sources": [str(p) for p in args.sources]}
        try:
            args.json.write_text(json.dumps(_finite(doc), indent=2))
        except OSError as exc:
            print(f"flightstack sysid: cannot write {args.json}: {exc.strerror or exc}", file=sys.stderr)
            return 1
    return 0


def _finite(x):
    """``x`` with every non-finite float as None (JSON has no infinity)."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return None if isinstance(x, float) and not math.isfinite(x) else x
