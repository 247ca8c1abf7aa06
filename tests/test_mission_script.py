"""A user's path: `flightstack sitl` in one process, the mission script in missions/ in another."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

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
