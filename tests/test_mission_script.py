"""A user's path: `flightstack sitl` in one process, a mission script of missions/ in another (each script
against its own SITL, as fast as it runs, on an ephemeral port)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from clients import Console
from mavlink_sitl import free_port

ROOT = Path(__file__).resolve().parents[1]


def test_fly_mission_script_flies_the_square_and_lands(tmp_path):
    port = free_port()              # the script's udpin port, named to both processes in advance
    sitl = subprocess.Popen([sys.executable, "-m", "flightstack.cli", "sitl", "--speedup", "5", "--seed", "3",
                             "--mavlink", f"udpout:127.0.0.1:{port}", "--log-dir", str(tmp_path)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        out = subprocess.run([sys.executable, str(ROOT / "missions" / "fly_mission.py"),
                              str(ROOT / "missions" / "square.waypoints"), "--connect", f"udpin:127.0.0.1:{port}",
                              "--timeout", "90"], capture_output=True, text=True, timeout=120)
    finally:
        sitl.terminate()
        sitl.wait(20)
    assert out.returncode == 0, out.stdout + out.stderr
    reached = [line for line in out.stdout.splitlines() if line.startswith("reached item")]
    assert [r.split()[2] for r in reached] == [f"{i}/6" for i in range(1, 7)]
    assert "landed and disarmed" in out.stdout
    (run_dir,) = tmp_path.iterdir()
    assert (run_dir / "flight.tlog").stat().st_size > 0


# ------------------------------------------------------------------------------------------ missions/*.py
def run_script(name: str, *args: str, vehicle: str = "quad", seed: int = 1, timeout_s: float = 180.0,
               mavsdk: bool = False) -> str:
    """``flightstack sitl`` (as fast as it runs, on an ephemeral port it prints) and ``missions/NAME`` dialling
    it; the script's output once it exited 0 and the SITL ended cleanly. The wall-clock limits are generous
    (a loaded 2-core machine runs these 2-3x slower); they only bound a failing flight."""
    sitl = Console([sys.executable, "-m", "flightstack.cli", "sitl", "--vehicle", vehicle, "--speedup", "0",
                    "--seed", str(seed), "--no-log", "--mavlink", "udpin:127.0.0.1:0"], ROOT)
    try:
        port = int(sitl.expect(r"MAVLink: udpin:127\.0\.0\.1:0 \(local 127\.0\.0\.1:(\d+)\)", 30)[1])
        url = f"udpout://127.0.0.1:{port}" if mavsdk else f"udpout:127.0.0.1:{port}"
        out = subprocess.run([sys.executable, str(ROOT / "missions" / name), "--connect", url, *args],
                             capture_output=True, text=True, timeout=timeout_s)
    finally:
        code = sitl.close(eof=False)
    print(out.stdout)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert code == 0, sitl.output[-2000:]
    return out.stdout


def figures(pattern: str, text: str) -> tuple[float, ...]:
    found = re.search(pattern, text)
    assert found, f"no line matching {pattern!r} in:\n{text}"
    return tuple(float(v) for v in found.groups())


def test_takeoff_hover_land():
    out = run_script("takeoff_hover_land.py", "--alt", "8", "--hover", "5", "--timeout", "120")
    drift, height = figures(r"hover: drift (\S+) m, height error (\S+) m", out)
    assert drift < 0.5 and height < 0.5
    assert out.rstrip().endswith("landed and disarmed")


def test_survey_reaches_every_waypoint_within_its_acceptance_radius():
    """20 legs (lanes) over the polygon; every waypoint's nearest reported position inside its 1 m radius."""
    out = run_script("survey.py", "--lanes", "20", "--spacing", "1.5", "--timeout", "150")
    reached, total, worst, _ = figures(r"waypoints reached: (\d+)/(\d+); nearest approach worst (\S+) m, "
                                       r"mean (\S+) m", out)
    assert reached == total == 40 and worst <= 1.0
    (photos,) = figures(r"photos: (\d+)", out)
    assert photos >= 15            # ~110 m of lanes and turns; a photo 4 m (in a straight line) from the last
    assert "survey complete" in out and "landed and disarmed" in out


def test_offboard_figure_eight():
    out = run_script("figure_eight.py", "--loops", "1", "--period", "16", "--size", "8", "--timeout", "120")
    rms, worst = figures(r"tracking error: rms (\S+) m, max (\S+) m", out)
    assert rms < 1.0 and worst < 1.5
    assert "landed and disarmed" in out


def test_plane_circuit_takes_off_flies_the_pattern_and_lands():
    out = run_script("plane_circuit.py", "--length", "700", "--width", "200", "--height", "50", "--timeout", "150",
                     vehicle="plane")
    assert [line.split()[2] for line in out.splitlines() if line.startswith("reached item")][:5] == \
        [f"{i}/6" for i in range(1, 6)]                # and the landing, unless the disarm comes first
    top, stopped = figures(r"highest (\S+) m; stopped (\S+) m from the runway start", out)
    assert 45.0 < top < 60.0 and stopped < 150.0 and "landed and disarmed" in out


def test_mavsdk_example():
    out = run_script("mavsdk_example.py", "--step-timeout", "60", mavsdk=True)
    (off,) = figures(r"stopped (\S+) m from the point", out)
    assert off < 1.0 and "landed and disarmed" in out
