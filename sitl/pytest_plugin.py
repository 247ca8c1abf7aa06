"""The flightstack pytest plugin (registered through the ``pytest11`` entry point): SITL scenario tests.

Fixtures:

``sitl_vehicle``
    A :class:`~sitl.sitl_vehicle.SitlVehicle`: ``flightstack sitl`` running in a subprocess and a connected
    pymavlink client with the scenario helpers (``take_off``, ``wait_altitude``, ``wait_mode``,
    ``wait_disarmed``, ``upload_mission``, ``fly_mission``, ``set_param``, …). Its options come from the
    test's ``@pytest.mark.sitl(vehicle=..., speedup=..., seed=..., home=..., wind=..., faults=..., params=...,
    mavsdk=...)`` marker, else from the ini defaults.
``sitl_vehicles``
    The factory behind it: ``sitl_vehicles.start(**options)`` starts one more (several per test are fine).

Every vehicle a test started is stopped when the test ends, passed or failed, and a failed test's report
gains a "flightstack SITL" section with the pid, the flight log and tlog paths and the console file. Each
vehicle has its own ports (bound to port 0 and read back) and a log folder under the test's ``tmp_path``,
so tests run in parallel (``pytest -n 2``) without clashing.

Ini options: ``sitl_speedup`` (default 0: as fast as it runs), ``sitl_timeout`` (wall seconds one client
may take in all, default 120). ``-p no:flightstack`` turns the plugin off.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from sitl.sitl_vehicle import SitlVehicle

SECTION = "flightstack SITL"
_STARTED = pytest.StashKey[list["SitlVehicle"]]()


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addini("sitl_speedup", "speedup of the SITL vehicles the fixtures start (0: as fast as it runs)",
                  default="0")
    parser.addini("sitl_timeout", "wall seconds a SITL vehicle's client may take in all", default="120")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "sitl(**options): options of the sitl_vehicle fixture's SITL (vehicle, "
                                       "speedup, seed, home, wind, faults, params, mavsdk, args)")


class SitlVehicles:
    """Starts SITL vehicles for one test and stops them all when it ends."""

    def __init__(self, node: pytest.Item, tmp_path: Path, defaults: dict[str, Any]):
        self._node = node
        self._tmp_path = tmp_path
        self._defaults = defaults
        self.started: list[SitlVehicle] = node.stash.setdefault(_STARTED, [])

    def start(self, **options: Any) -> SitlVehicle:
        """A new vehicle (options: those of :class:`~sitl.sitl_vehicle.SitlVehicle`, over the ini defaults),
        its client connected."""
        from sitl.sitl_vehicle import SitlVehicle
        workdir = self._tmp_path / f"sitl-{len(self.started)}"
        vehicle = SitlVehicle(workdir, **{**self._defaults, **options})
        self.started.append(vehicle)
        return vehicle

    def stop_all(self) -> None:
        for vehicle in self.started:
            vehicle.stop()


@pytest.fixture
def sitl_vehicles(request: pytest.FixtureRequest, tmp_path: Path):
    """Starts ``flightstack sitl`` vehicles: ``sitl_vehicles.start(vehicle="plane", seed=3, ...)`` returns a
    connected SitlVehicle; all are stopped when the test ends."""
    ini = request.config.getini
    vehicles = SitlVehicles(request.node, tmp_path, {"speedup": float(ini("sitl_speedup")),
                                                     "timeout_s": float(ini("sitl_timeout"))})
    yield vehicles
    vehicles.stop_all()


@pytest.fixture
def sitl_vehicle(request: pytest.FixtureRequest, sitl_vehicles: SitlVehicles):
    """A ``flightstack sitl`` vehicle with the options of the test's ``@pytest.mark.sitl(...)``, its pymavlink
    client connected (a SitlVehicle: take_off, wait_altitude, wait_mode, wait_disarmed, fly_mission, …)."""
    marker = request.node.get_closest_marker("sitl")
    if marker is not None and marker.args:
        raise pytest.UsageError("@pytest.mark.sitl takes keyword options only")
    return sitl_vehicles.start(**(marker.kwargs if marker is not None else {}))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    report = yield
    started = item.stash.get(_STARTED, [])
    if report.failed and started:
        report.sections.append((SECTION, "\n".join(v.report() for v in started)))
        for v in started:                        # junitxml's <properties> too
            paths = [("flight_log", str(v.flight_log_path)), ("tlog", str(v.tlog_path))]
            item.user_properties.extend(p for p in paths if p not in item.user_properties)
    return report
