"""The parameter store: typed, range-checked values declared once in :mod:`flightstack.param_table`.

Parameters persist as ArduPilot/MAVProxy ``.parm`` text (``NAME VALUE`` per line, ``#`` comments), so
``param save``/``param load`` files from MAVProxy read back unchanged.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

MAX_NAME_LEN = 16   # MAVLink PARAM_VALUE.param_id is 16 bytes


@dataclass(frozen=True, slots=True)
class ParamDef:
    name: str
    default: float
    min: float
    max: float
    unit: str
    doc: str
    integer: bool = False

    def __post_init__(self) -> None:
        if len(self.name) > MAX_NAME_LEN:
            raise ValueError(f"parameter name {self.name!r} exceeds {MAX_NAME_LEN} characters")
        if not self.min <= self.default <= self.max:
            raise ValueError(f"default of {self.name} outside [{self.min}, {self.max}]")


class ParamError(ValueError):
    """An unknown parameter or an out-of-range value."""


class ParamStore:
    """Current values of a fixed, ordered set of parameters. Index order is declaration order."""

    def __init__(self, defs: Iterable[ParamDef], path: str | os.PathLike | None = None):
        self._defs: dict[str, ParamDef] = {}
        self._names: list[str] = []
        self._values: dict[str, float] = {}
        self._declare(defs)
        self._listeners: list[Callable[[str, float], None]] = []
        self._guards: dict[str, Callable[[float], str | None]] = {}
        self.path = Path(path) if path is not None else None
        if self.path is not None and self.path.exists():
            self.load(self.path)

    def _declare(self, defs: Iterable[ParamDef]) -> list[str]:
        names = []
        for d in defs:
            if d.name in self._defs:
                raise ValueError(f"parameter {d.name} declared twice")
            self._defs[d.name] = d
            self._values[d.name] = float(d.default)
            names.append(d.name)
        self._names += names
        return names

    def register(self, defs: Iterable[ParamDef]) -> None:
        """Append parameters another component declares (the simulator's ``SIM_*``, as ArduPilot SITL's sit
        in the vehicle's list), after the table's; their values in the parameter file are applied."""
        names = self._declare(defs)
        if self.path is not None and self.path.exists():
            self.load(self.path, only=frozenset(names))

    def __len__(self) -> int:
        return len(self._names)

    def __contains__(self, name: str) -> bool:
        return name in self._defs

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def names(self) -> list[str]:
        return list(self._names)

    def index(self, name: str) -> int:
        return self._names.index(name)

    def name_at(self, index: int) -> str:
        return self._names[index]

    def definition(self, name: str) -> ParamDef:
        try:
            return self._defs[name]
        except KeyError:
            raise ParamError(f"unknown parameter {name}") from None

    def check(self, name: str, value: float) -> float:
        """Return ``value`` as stored (integers rounded) or raise :class:`ParamError` with the reason."""
        d = self.definition(name)
        value = float(value)
        if not math.isfinite(value):
            raise ParamError(f"{name}: value {value} is not finite")
        if d.integer:
            value = float(round(value))
        if not d.min <= value <= d.max:
            raise ParamError(f"{name}: {value:g} outside range [{d.min:g}, {d.max:g}] {d.unit}".rstrip())
        return value

    def set(self, name: str, value: float, persist: bool = True) -> float:
        value = self.check(name, value)
        if self._values[name] != value:
            guard = self._guards.get(name)
            why = guard(value) if guard is not None else None
            if why:
                raise ParamError(f"{name}: {why}")
            self._values[name] = value
            for listener in self._listeners:
                listener(name, value)
            if persist and self.path is not None:
                self.save(self.path)
        return value

    def on_change(self, listener: Callable[[str, float], None]) -> None:
        self._listeners.append(listener)

    def guard(self, name: str, check: Callable[[float], str | None]) -> None:
        """``check(new_value)`` runs before a change of ``name`` is applied; a returned reason refuses it
        (:meth:`set` raises :class:`ParamError` with the reason, the value stays)."""
        self.definition(name)
        self._guards[name] = check

    def as_dict(self) -> dict[str, float]:
        return dict(self._values)

    def load(self, path: str | os.PathLike, only: frozenset[str] | None = None) -> list[str]:
        """Apply a ``.parm`` file (only the names in ``only``, if given). Unknown names and bad values are
        skipped; their complaints are returned so the caller can report them. Nothing is applied if the
        file cannot be read."""
        problems: list[str] = []
        text = Path(path).read_text()
        for lineno, raw in enumerate(text.splitlines(), 1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            parts = line.replace(",", " ").split()
            if len(parts) < 2:
                problems.append(f"{path}:{lineno}: expected 'NAME VALUE'")
                continue
            if only is not None and parts[0] not in only:
                continue
            try:
                self.set(parts[0], float(parts[1]), persist=False)
            except (ParamError, ValueError) as exc:
                problems.append(f"{path}:{lineno}: {exc}")
        return problems

    def save(self, path: str | os.PathLike) -> None:
        """Write every value atomically (a kill mid-write leaves the old file intact)."""
        path = Path(path)
        tmp = path.with_suffix(path.suffix + ".tmp")
        with open(tmp, "w") as f:
            for n in self._names:
                f.write(f"{n} {self._values[n]:.9g}\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)


def default_store(path: str | os.PathLike | None = None, vehicle: str = "quad") -> ParamStore:
    """The parameter table of ``vehicle`` ("quad" or "plane"), loaded from ``path`` if it exists."""
    if vehicle == "plane":
        from flightstack.plane.params import plane_params
        return ParamStore(plane_params(), path)
    if vehicle != "quad":
        raise ValueError(f"unknown vehicle {vehicle!r}")
    from flightstack.param_table import PARAMS
    return ParamStore(PARAMS, path)
