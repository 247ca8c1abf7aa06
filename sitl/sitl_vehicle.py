"""A ``flightstack sitl`` subprocess, started as a user starts it, and the ground-station client connected to
it: what the pytest plugin (:mod:`sitl.pytest_plugin`) hands a scenario test.

The client binds ``udpin:127.0.0.1:0`` first and the simulator is told the port it got
(``--mavlink udpout:127.0.0.1:PORT``), so any number of vehicles (tests, xdist workers) run side by side
without a port being chosen in advance. With ``mavsdk=True`` the simulator also listens on a port of its own
choosing (``udpin:127.0.0.1:0``, read back from its console), which :attr:`SitlVehicle.mavsdk_url` names in
MAVSDK's spelling. The flight log and tlog go to a folder of ``workdir``; the console to ``console.txt``.
"""

from __future__ import annotations

import contextlib
import re
import signal
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from flightstack.gcs.vehicle_client import FlightFailed, Vehicle
from flightstack.mavlink import mission_client
from pymavlink import mavutil

FLIGHT_LOG_FILE = "flight.arrow"
TLOG_FILE = "flight.tlog"
CONSOLE_FILE = "console.txt"
#: the console line naming the simulator's own ``udpin`` port (sitl/frontend.py prints it before flying)
_UDPIN_LINE = re.compile(r"udpin:127\.0\.0\.1:0 \(local 127\.0\.0\.1:(\d+)\)")


def sitl_argv(vehicle: str, speedup: float, seed: int, log_dir: Path, links: Sequence[str],
              home: Sequence[float] | None = None, wind: Sequence[float] | None = None,
              params_file: Path | None = None, args: Sequence[str] = ()) -> list[str]:
    """The ``flightstack sitl`` command line for these options (``home``: lat, lon, alt m[, heading deg];
    ``wind``: speed m/s, from-direction deg[, gust m/s])."""
    argv = [sys.executable, "-m", "flightstack.cli", "sitl", "--vehicle", vehicle, "--speedup", f"{speedup:g}",
            "--seed", str(seed), "--log-dir", str(log_dir)]
    for link in links:
        argv += ["--mavlink", link]
    if home is not None:
        argv += ["--home", ",".join(f"{v:.9g}" for v in home)]
    if wind is not None:
        argv += ["--wind", ",".join(f"{v:g}" for v in wind)]
    if params_file is not None:
        argv += ["--params", str(params_file)]
    return argv + list(args)


def write_parm(path: Path, values: Mapping[str, float]) -> Path:
    """``values`` as a ``.parm`` file (``NAME VALUE`` per line)."""
    path.write_text("".join(f"{name} {value:.9g}\n" for name, value in values.items()))
    return path


class SitlVehicle(Vehicle):
    """``flightstack sitl`` for one vehicle in a subprocess, with this client connected to it.

    ``faults`` are ``SIM_*`` parameters (sitl/faults.py) and ``params`` any others; both are in force from
    boot (a ``--params`` file). :meth:`stop` ends the simulator (SIGTERM, then SIGKILL) and closes the link;
    the log folder then holds the complete flight log and tlog."""

    def __init__(self, workdir: Path, vehicle: str = "quad", speedup: float = 0.0, seed: int = 0,
                 home: Sequence[float] | None = None, wind: Sequence[float] | None = None,
                 faults: Mapping[str, float] | None = None, params: Mapping[str, float] | None = None,
                 mavsdk: bool = False, args: Sequence[str] = (), timeout_s: float = 120.0,
                 connect_timeout_s: float = 60.0):
        not_faults = sorted(name for name in faults or {} if not name.startswith("SIM_"))
        if not_faults:
            raise ValueError(f"faults are SIM_* parameters; give {not_faults} as params")
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.log_root = self.workdir / "logs"
        self.console_path = self.workdir / CONSOLE_FILE
        self.vehicle_kind = vehicle
        values = {**(params or {}), **(faults or {})}
        params_file = write_parm(self.workdir / "params.parm", values) if values else None
        link = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255,
                                          source_component=mavutil.mavlink.MAV_COMP_ID_MISSIONPLANNER,
                                          dialect="ardupilotmega", autoreconnect=False)
        self.gcs_port = link.port.getsockname()[1]
        links = [f"udpout:127.0.0.1:{self.gcs_port}"] + (["udpin:127.0.0.1:0"] if mavsdk else [])
        self.argv = sitl_argv(vehicle, speedup, seed, self.log_root, links, home, wind, params_file, args)
        with open(self.console_path, "w") as console:
            self.proc = subprocess.Popen(self.argv, stdin=subprocess.DEVNULL, stdout=console,
                                         stderr=subprocess.STDOUT)
        self.pid = self.proc.pid
        self.mavsdk_url: str | None = None
        try:
            super().__init__(link, timeout_s, connect_timeout_s, alive=self.running)
            self.run_dir = self._find_run_dir()
            if mavsdk:
                self.mavsdk_url = f"udpout://127.0.0.1:{self._udpin_port()}"
        except (mission_client.MissionClientError, FlightFailed) as exc:
            link.close()
            ended = self.proc.poll()
            self.stop()
            why = f"exited {ended} before its first heartbeat" if ended is not None else f"did not come up ({exc})"
            raise FlightFailed(f"flightstack sitl {why}; {self.console_tail()}") from None

    @property
    def flight_log_path(self) -> Path:
        return self.run_dir / FLIGHT_LOG_FILE

    @property
    def tlog_path(self) -> Path:
        return self.run_dir / TLOG_FILE

    def _find_run_dir(self) -> Path:
        """The timestamped folder ``flightstack sitl`` made under ``--log-dir`` (before its first heartbeat)."""
        runs = sorted(p for p in self.log_root.iterdir() if p.is_dir()) if self.log_root.is_dir() else []
        if len(runs) != 1:
            raise FlightFailed(f"expected one log folder in {self.log_root}, found {[p.name for p in runs]}")
        return runs[0]

    def _udpin_port(self) -> int:
        found = _UDPIN_LINE.search(self.console_path.read_text())
        if found is None:
            raise FlightFailed("the simulator's console names no udpin port")
        return int(found[1])

    @contextlib.asynccontextmanager
    async def mavsdk_system(self, timeout_s: float = 30.0):
        """A MAVSDK-Python (``mavsdk.asyncio``) System connected to this vehicle; needs ``mavsdk=True``. Use
        ``async with vehicle.mavsdk_system() as system: TelemetryAsync(system)…``."""
        if self.mavsdk_url is None:
            raise ValueError("start the vehicle with mavsdk=True for a MAVSDK link")
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
            await sdk.add_any_connection(self.mavsdk_url)
            system = await sdk.first_autopilot(timeout_s=timeout_s)
            if system is None:
                raise FlightFailed(f"MAVSDK heard no autopilot on {self.mavsdk_url} within {timeout_s:g} s")
            yield system

    def console_tail(self, lines: int = 20) -> str:
        text = self.console_path.read_text(errors="replace").splitlines() if self.console_path.exists() else []
        return f"console {self.console_path} (last {lines} lines):\n" + "\n".join(text[-lines:])

    def running(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 20.0) -> int:
        """End the simulator: SIGTERM (it closes its log), SIGKILL after ``timeout_s``; close the link. Its
        exit code (negative: the signal that ended it)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        self.proc.wait()
        if hasattr(self, "conn"):
            self.conn.close()
        return self.proc.returncode

    def report(self) -> str:
        """Where this flight's records are (for a failed test's report)."""
        state = "running until teardown" if self.running() else f"exited {self.proc.returncode}"
        return (f"{self.vehicle_kind} SITL pid {self.pid} ({state}), GCS port {self.gcs_port}\n"
                f"flight log: {self.flight_log_path}, tlog: {self.tlog_path}\nconsole: {self.console_path}")

    def __repr__(self) -> str:
        return f"SitlVehicle({self.vehicle_kind}, pid {self.pid}, port {self.gcs_port})"

