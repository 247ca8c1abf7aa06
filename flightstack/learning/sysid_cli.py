"""``flightstack sysid``: identify the quadrotor model from flight logs or a dataset and print each figure
beside a reference model's (the MJCF's, passed in by the CLI front end) with the error in percent.

Only what the rigid-body model holds is fitted (:func:`rigid_body_flights`): a flight whose run metadata
records wind is skipped, and the span of each ``Disturbance:`` event in a flight's log
(:mod:`flightstack.logs.disturbances`: a throw, a payload change from then on) is left out, ±0.5 s; each
skip is said on stderr. A dataset carries the logs' events per flight, so it gives the same selection.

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

ARM_PARAM = "FRAME_ARM_M"            # the vehicle's parameter table has the arm length (not the mass)


@dataclass(frozen=True)
class Source:
    """One flight as read: its identification columns, time column, run metadata and logged events."""
    name: str
    data: "SysidData"
    t_s: "np.ndarray"
    run: dict
    events: list[dict]             # {"t_us", "severity", "text"}, as the flight log's events stream


def read_sources(paths: list[Path]) -> list[Source]:
    """Flights from each path: a flightstack log folder, a folder of log folders, or a dataset file, read
    as :mod:`flightstack.learning.dataset` reads them. Raises ValueError (SysidError, DatasetError)
    naming the source."""
    from flightstack.learning.dataset import expand_sources, load_dataset, read_source
    from flightstack.learning.sysid import SysidError
    sources = []
    for path in expand_sources(paths):
        if path.is_dir():
            flight = read_source(path)
            column = partial(_table_column, flight.table)
            sources.append(Source(flight.source, _flight(flight.source, column, 1.0 / flight.rate_hz),
                                  column("t_s"), flight.run, flight.events))
        elif path.is_file():
            ds = load_dataset(path)
            for info, rows in zip(ds.flights, ds.flight_slices()):
                name = f"{path} ({info.get('source')})"
                column = partial(_dataset_column, ds, rows)
                sources.append(Source(name, _flight(name, column, 1.0 / info["rate_hz"]), column("t_s"),
                                      info.get("run") or {}, info.get("events") or []))
        else:
            raise SysidError(f"{path}: no such file or folder")
    return sources


def _table_column(table, name: str) -> np.ndarray:
    if name not in table.column_names:
        raise KeyError(name)
    return table.column(name).to_numpy()


def _dataset_column(ds, rows: slice, name: str) -> np.ndarray:
    return ds.column(name)[rows]


def _flight(name: str, column, dt_s: float) -> "SysidData":
    from flightstack.learning.sysid import SysidData, SysidError
    try:
        return SysidData.from_columns(column, dt_s)
    except SysidError as exc:
        raise SysidError(f"{name}: {exc}") from None


DISTURBANCE_MARGIN_S = 0.5        # left out either side of a disturbance's span (filter edges, recovery)
MIN_FLIGHT_S = 1.0                # a flight with less undisturbed airborne time than this is skipped


def wind_of(run: dict) -> tuple[float, float] | None:
    """(steady, gust) wind in m/s from a log's run metadata; None when it does not record any."""
    wind = run.get("wind")
    if not isinstance(wind, dict):
        return None
    return float(wind.get("speed_mps", 0.0)), float(wind.get("gust_mps", 0.0))


def rigid_body_flights(sources: list[Source]) -> tuple[list["SysidData"], list[Source], list[str]]:
    """What the rigid-body model holds: flights in still air, without the spans of their ``Disturbance:``
    events (:mod:`flightstack.logs.disturbances`; a lasting one, such as a payload, to the end). Returns
    the flights to fit, their sources, and one line per flight skipped or span left out, with why."""
    import dataclasses

    from flightstack.logs.disturbances import disturbances
    kept, kept_sources, notes = [], [], []
    for src in sources:
        wind = wind_of(src.run)
        if wind is None:
            notes.append(f"{src.name}: no wind recorded; fitted as if flown in still air")
        elif wind[0] > 0.0 or wind[1] > 0.0:
            notes.append(f"skipped {src.name}: flown in wind ({wind[0]:.1f} m/s, gusts {wind[1]:.1f} m/s); "
                         "the fit needs still air")
            continue
        keep = src.data.airborne.copy()
        for d in disturbances(src.events):
            start_s, end_s = d.t_s - DISTURBANCE_MARGIN_S, d.t_s + d.span_s + DISTURBANCE_MARGIN_S
            keep &= (src.t_s < start_s) | (src.t_s > end_s)
            until = "the end" if d.lasting else f"{end_s:.2f} s"
            notes.append(f"{src.name}: left out {start_s:.2f} s to {until}: {d.text}")
        if keep.sum() * src.data.dt_s < MIN_FLIGHT_S:
            notes.append(f"skipped {src.name}: under {MIN_FLIGHT_S:g} s of undisturbed airborne flight")
            continue
        kept.append(dataclasses.replace(src.data, airborne=keep))
        kept_sources.append(src)
    return kept, kept_sources, notes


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
    from flightstack.learning.sysid import SysidError, identify
    try:
        sources = read_sources(args.sources)
        flights, kept, notes = rigid_body_flights(sources)
        for note in notes:
            print(f"flightstack sysid: {note}", file=sys.stderr)
        if not flights:
            raise SysidError(f"none of the {len(sources)} flights is usable (see above)")
        known = _known(args, [s.run for s in kept], reference)
        ident = identify(flights, known)
    except (ValueError, OSError) as exc:
        print(f"flightstack sysid: {exc}", file=sys.stderr)
        return 2
    rows = comparison_rows(ident, reference)
    print(f"{len(flights)} of {len(sources)} flights, {ident.samples} airborne samples; fit residual RMS: "
          f"specific force z {ident.rms_accel_z_mps2:.3g} m/s², xy {ident.rms_accel_xy_mps2:.3g} m/s², torque/mass "
          f"{ident.rms_angular_per_mass:.3g} N m/kg")
    print(format_table(rows, ref_name))
    if args.model is not None:
        try:
            args.model.write_text(ident.model().to_json())
        except OSError as exc:
            print(f"flightstack sysid: cannot write {args.model}: {exc.strerror or exc}", file=sys.stderr)
            return 1
    if args.json is not None:
        doc = {"model": json.loads(ident.model().to_json()), "identification": asdict(ident),
               "reference": json.loads(reference.to_json()) if reference is not None else None,
               "figures": [asdict(r) | {"error_pct": r.error_pct} for r in rows],
               "sources": [str(p) for p in args.sources], "flights_used": [s.name for s in kept],
               "left_out": notes}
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
