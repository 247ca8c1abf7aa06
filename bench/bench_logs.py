"""What the flight log and a long run cost: log size per flight-hour and write cost per step (today's
float64 layout beside the typed, compressed one, on the same flight), steps lost to ``kill -9``, RSS over
a long hover, and start-up to the first HEARTBEAT.

    python bench/bench_logs.py [--hover-s 120] [--hours 2] [--startups 5] [--skip rss,startup,...]

* size: one hovering flight (seed 1, 10 m, GUIDED) is flown with its log in format 2's layout (every
  column float64, uncompressed: lossless), read back, and its rows written again by format 2's own writer
  (``flightstack/logs/flight_log.py`` as of commit ``FORMAT_2_COMMIT``, from git) and by today's in each
  layout; bytes of ``flight.arrow`` per row, times 400 rows a second, give MB per flight-hour, and the CPU
  time of ``append`` (with its batch writes and ``close``) per row, best of 5, the write cost per step.
* kill: a child process hovers with its log on and is killed with SIGKILL; the steps it had taken (a
  shared-memory counter) minus the rows its log holds are the steps lost.
* rss: a hovering quad with its log and MAVLink telemetry to one client (a listener in its own process)
  runs ``--hours`` of sim time at ``--speedup 0``; its resident set is printed every 10 sim-minutes.
  The battery is made 100 Ah (and the autopilot told so) so that it can hover that long.
* startup: ``flightstack sitl`` is spawned with ``--mavlink udpout`` to a loopback socket bound to port 0;
  the time from spawn to the first HEARTBEAT decoded by pymavlink, median of ``--startups``.
"""

from __future__ import annotations

import argparse
import gc
import importlib.util
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
from pymavlink.dialects.v20 import common as mavlink2
from telemetry_sink import TelemetrySink

from flightstack.logs.flight_log import FLIGHT_FILE, FlightLogWriter, read_flight_log
from sitl.eval_scenarios import take_off
from sitl.simulation import SimConfig, Simulation

REPO = Path(__file__).resolve().parents[1]
FORMAT_2_COMMIT = "52baaa5"           # the last commit whose writer wrote format 2
ROWS_PER_HOUR = 400 * 3600
BATTERY_MAH = 100_000                 # the largest BATT_CAPACITY: a two-hour hover draws about 20 Ah


def hovering_sim(log_dir: Path | None, seed: int = 1, **kw) -> Simulation:
    sim = Simulation(SimConfig(seed=seed, speedup=0, log_dir=log_dir), **kw)
    if not take_off(sim, settle_s=2.0, height_m=10.0):
        raise RuntimeError("the bench quad did not reach its 10 m hover")
    return sim


def resident_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


# ---------------------------------------------------------------------------------------------- size
def format_2_writer(tmp: Path):
    """FlightLogWriter as format 2 had it (from git), or None where the history is not at hand."""
    try:
        source = subprocess.run(["git", "show", f"{FORMAT_2_COMMIT}:flightstack/logs/flight_log.py"], cwd=REPO,
                                capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    (tmp / "flight_log_format2.py").write_text(source)
    spec = importlib.util.spec_from_file_location("flight_log_format2", tmp / "flight_log_format2.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module                  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module.FlightLogWriter


def write_cost(rows: np.ndarray, columns: list[str], folder: Path, writer=FlightLogWriter,
               **layout) -> tuple[float, float]:
    """(bytes per row of flight.arrow, CPU µs per appended row) for ``rows`` written in ``layout``."""
    t0 = time.process_time()
    with writer(folder, columns, {"bench": True}, **layout) as log:
        for row in rows:
            log.append(row)
    cpu = time.process_time() - t0
    return (folder / FLIGHT_FILE).stat().st_size / len(rows), 1e6 * cpu / len(rows)


def bench_size(hover_s: float, tmp: Path) -> None:
    source = tmp / "source"
    with hovering_sim(None) as sim:          # the log starts at the hover: no ground time in the figure
        columns = sim.log_columns
        sim.log = FlightLogWriter(source, columns, {"bench": True}, compression=None,
                                  column_types=dict.fromkeys(columns, pa.float64()))
        sim.run_for(hover_s)
    log = read_flight_log(source)
    rows = np.column_stack([log.column(c) for c in columns])
    print(f"size and write cost: {len(rows)} rows of {len(columns)} columns ({hover_s:.0f} s of a 10 m hover, "
          f"seed 1); CPU time, best of 5")
    layouts = {"format 3, float64 uncompressed": {"compression": None,
                                                  "column_types": dict.fromkeys(columns, pa.float64())},
               "format 3, typed, uncompressed": {"compression": None},
               "format 3, typed + ZSTD": {"compression": "zstd"},
               "format 3, typed + LZ4 (default)": {}}
    old = format_2_writer(tmp)
    if old is None:
        print(f"  (format 2's writer: no git history with commit {FORMAT_2_COMMIT} here, row left out)")
    else:
        layouts = {"format 2 (today's writer)": {"writer": old}, **layouts}
    for k, (label, layout) in enumerate(layouts.items()):
        runs = [write_cost(rows, columns, tmp / f"layout{k}-{rep}", **layout) for rep in range(5)]
        size, cost = runs[0][0], min(r[1] for r in runs)
        print(f"  {label:32s} {size:7.1f} B/row  {size * ROWS_PER_HOUR / 1e6:7.1f} MB per flight-hour  "
              f"write {cost:5.2f} us per step")


# ---------------------------------------------------------------------------------------------- kill
KILL_CHILD = """
    import sys
    import numpy as np
    from sitl.eval_scenarios import take_off
    from sitl.simulation import SimConfig, Simulation
    counter = np.memmap(sys.argv[2], dtype=np.int64, mode="r+", shape=(1,))
    sim = Simulation(SimConfig(seed=1, speedup=0, log_dir=sys.argv[1]))
    def count(sim):
        counter[0] += 1                  # steps taken, each logged (a page of shared memory survives the kill)
    sim.step_hooks.append(count)
    take_off(sim, settle_s=2.0, height_m=10.0)
    while True:
        sim.step()
"""


def bench_kill(tmp: Path, run_s: float = 30.0) -> None:
    counter_path = tmp / "counter.bin"
    np.zeros(1, np.int64).tofile(counter_path)
    counter = np.memmap(counter_path, dtype=np.int64, mode="r", shape=(1,))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    child = subprocess.Popen([sys.executable, "-c", textwrap.dedent(KILL_CHILD), str(tmp / "killed"),
                              str(counter_path)], env=env)
    try:
        deadline = time.monotonic() + 300
        while counter[0] < run_s * 400 + 137 and child.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait()
    log = read_flight_log(tmp / "killed")
    ran, lost = int(counter[0]), int(counter[0]) - len(log)
    print(f"kill -9 after {ran} steps ({ran / 400:.1f} s sim): the log holds {len(log)} rows "
          f"(truncated={log.truncated}, {log.unread_bytes} bytes unread): {lost} steps = {lost / 400:.3f} s lost "
          f"({'< 1 s' if lost < 400 else 'NOT < 1 s'})")


# ---------------------------------------------------------------------------------------------- rss
def bench_rss(hours: float, tmp: Path, every_min: float = 10.0) -> None:
    sink = TelemetrySink()
    sim = Simulation(SimConfig(seed=1, speedup=0, log_dir=tmp / "long"))
    sim.battery.capacity_mah = BATTERY_MAH
    sim.params.set("BATT_CAPACITY", BATTERY_MAH, persist=False)
    sim.attach_mavlink([sink.url])
    if not take_off(sim, settle_s=2.0, height_m=10.0):
        raise RuntimeError("the bench quad did not reach its 10 m hover")
    ap = sim.autopilot
    gc.collect()
    start_mb, t0 = resident_mb(), time.perf_counter()
    print(f"RSS over a {hours:g} h hover at --speedup 0, log on, telemetry to one client:")
    print(f"  sim {0:6.1f} min  RSS {start_mb:7.1f} MB")
    chunks = round(hours * 60 / every_min)
    for k in range(1, chunks + 1):
        sim.run_for(every_min * 60)
        mb = resident_mb()
        print(f"  sim {k * every_min:6.1f} min  RSS {mb:7.1f} MB  ({mb - start_mb:+6.1f} MB)  "
              f"{k * every_min * 60 / (time.perf_counter() - t0):5.1f}x real time  mode {ap.mode} "
              f"armed {ap.armed} alt {-(ap.state.pos_ned_m[2] - ap.home_ned_m[2]):5.2f} m  "
              f"events {len(ap.events.history)}", flush=True)
    sim.close()
    datagrams, _ = sink.close()
    print(f"  RSS growth over {hours:g} h of hover: {resident_mb() - start_mb:+.1f} MB (closed); "
          f"client received {datagrams} datagrams")


# ---------------------------------------------------------------------------------------------- startup
def time_to_heartbeat(tmp: Path, timeout_s: float = 60.0) -> float:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    cmd = [sys.executable, "-m", "flightstack.cli", "sitl", "--vehicle", "quad", "--speedup", "1",
           "--duration", str(timeout_s), "--log-dir", str(tmp), "--mavlink",
           f"udpout:127.0.0.1:{sock.getsockname()[1]}"]
    t0 = time.perf_counter()
    child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, cwd=REPO)
    try:
        while time.perf_counter() - t0 < timeout_s:
            try:
                data = sock.recv(65536)
            except socket.timeout:
                if child.poll() is not None:
                    raise RuntimeError(f"flightstack sitl exited with {child.returncode} before a HEARTBEAT")
                continue
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "HEARTBEAT":
                    return time.perf_counter() - t0
        raise RuntimeError("no HEARTBEAT")
    finally:
        child.kill()
        child.wait()
        sock.close()


def bench_startup(n: int, tmp: Path) -> None:
    times = [time_to_heartbeat(tmp / f"start{k}") for k in range(n)]
    print(f"start-up to first HEARTBEAT (flightstack sitl, spawn to pymavlink decode): median "
          f"{statistics.median(times):.2f} s of {n} ({', '.join(f'{t:.2f}' for t in times)})")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hover-s", type=float, default=120.0, help="sim seconds of hover for the size figures")
    ap.add_argument("--hours", type=float, default=2.0, help="sim hours of hover for the RSS figure")
    ap.add_argument("--startups", type=int, default=5)
    ap.add_argument("--skip", default="", help="comma-separated parts to skip: size, kill, rss, startup")
    args = ap.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    with tempfile.TemporaryDirectory(prefix="flightstack-bench-logs-") as tmp:
        tmp = Path(tmp)
        if "rss" not in skip:                # first, so that nothing the other parts left counts
            bench_rss(args.hours, tmp)
        if "size" not in skip:
            bench_size(args.hover_s, tmp)
        if "kill" not in skip:
            bench_kill(tmp)
        if "startup" not in skip:
            bench_startup(args.startups, tmp)


if __name__ == "__main__":
    main()
