"""The command line a user meets first: help, version, bad input, a real run, a killed run. Runs here listen on
an ephemeral port (``--mavlink udpin:127.0.0.1:0``) rather than sending to the default 14550 and 14540,
which belong to the README's tests (tests/test_readme.py)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

import pytest

import flightstack
from flightstack.logs.flight_log import read_flight_log

CLI = [sys.executable, "-m", "flightstack.cli"]
QUIET_LINK = ["--mavlink", "udpin:127.0.0.1:0"]


def run(*args, timeout=120):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


def test_help_and_version():
    assert run("--help").returncode == 0
    out = run("--version")
    assert out.returncode == 0 and flightstack.__version__ in out.stdout
    assert "--speedup" in run("sitl", "--help").stdout


@pytest.mark.parametrize("args, message", [
    (["--vehicle", "blimp"], "invalid choice"),
    (["--home", "47.3,north,400"], "LAT,LON,ALT_M"),
    (["--home", "147.3,8.5,400"], "out of range"),
    (["--duration", "-5"], "≥ 0"),
    (["--speedup", "fast"], "number"),
    (["--wind", "5"], "SPEED_MPS,DIR_DEG"),
])
def test_bad_arguments_exit_2_with_a_clear_message(args, message):
    out = run("sitl", *args)
    assert out.returncode == 2
    assert message in out.stderr


def test_sitl_runs_for_duration_and_writes_a_log(tmp_path):
    out = run("sitl", "--vehicle", "quad", "--speedup", "0", "--duration", "5", "--seed", "2",
              "--log-dir", str(tmp_path), "--demo", *QUIET_LINK)
    assert out.returncode == 0, out.stderr
    for event in ("Mode GUIDED", "Arming motors"):                 # whole event lines: "[  2.21s] INFO: Mode GUIDED"
        assert re.search(rf"^\[\s*[\d.]+s\] INFO: {event}$", out.stdout, re.MULTILINE), out.stdout
    (folder,) = tmp_path.iterdir()
    log = read_flight_log(folder)
    assert not log.truncated
    assert abs(log.column("t_s")[-1] - 5.0) < 0.01
    assert log.run["seed"] == 2


def test_kill_9_mid_flight_loses_at_most_one_second(tmp_path):
    proc = subprocess.Popen([*CLI, "sitl", "--speedup", "1", "--log-dir", str(tmp_path), "--demo", *QUIET_LINK],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:          # wait until at least 4 s of sim have been flown
            line = proc.stdout.readline()
            if line.startswith("t=") and float(line[2:].split("s")[0]) >= 4.0:
                break
        sim_time_at_kill_s = float(line[2:].split("s")[0])
        time.sleep(0.7)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        proc.kill()
    (folder,) = tmp_path.iterdir()
    log = read_flight_log(folder)
    assert log.truncated
    last_s = log.column("t_s")[-1]
    assert last_s >= sim_time_at_kill_s + 0.7 - 1.0 - 0.1


@pytest.mark.parametrize("home", ["-35.363261,149.165230,584", "-35.363261,149.165230,584,353"])
def test_home_south_or_west_in_the_plain_form(tmp_path, home):
    """ArduPilot's default SITL home, written as ArduPilot users write it: ``--home -35.36,...`` (no ``=``)."""
    out = run("sitl", "--speedup", "0", "--duration", "0.5", "--home", home, "--log-dir", str(tmp_path),
              *QUIET_LINK)
    assert out.returncode == 0, out.stderr
    (folder,) = tmp_path.iterdir()
    lat, lon, alt = (float(v) for v in home.split(",")[:3])
    assert read_flight_log(folder).run["home"] == pytest.approx([lat, lon, alt])
