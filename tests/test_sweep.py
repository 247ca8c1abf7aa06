"""``flightstack sweep`` and the one runner of many seeded jobs behind it (:mod:`flightstack.runs.parallel`):
the same table, CSV and JSON from a process pool and from a real Ray instance started here on loopback
(``ray start``), the built-in scenarios flown in the full SITL, a user's scenario file, seed lists, and
``flightstack train --seeds … --ray`` / ``evaluate --ray`` on the same Ray instance."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from flightstack.cli import main as cli_main
from flightstack.runs.local_ray import LocalRayHead
from flightstack.runs.ray_cluster import INSTALL_HINT, RayUnavailable, bootstrap_address, connect, is_loopback
from flightstack.runs.seeds import parse_seeds
from sitl.sweep_scenarios import SCENARIOS, distance_to_route_m

REPO = Path(__file__).resolve().parents[1]
RAY_CPUS = 2


@pytest.fixture(scope="module")
def ray_instance(tmp_path_factory):
    """A real Ray head on 127.0.0.1 with 2 CPUs, ended with the module; yields (address, its clients'
    environment)."""
    with LocalRayHead(RAY_CPUS, tmp_path_factory.mktemp("ray")) as head:
        yield head.address, {**head.client_env(), "PYTHONPATH": str(REPO)}


def _cli(env: dict, *argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flightstack.cli", *argv], env=env, capture_output=True,
                          text=True, timeout=300)


def _table(stdout: str) -> list[str]:
    """The table: everything printed but the timing and 'wrote' lines."""
    return [line for line in stdout.splitlines() if "scenarios/min" not in line and not line.startswith("wrote ")]


def test_sweep_on_a_local_ray_instance_gives_the_process_pool_table(ray_instance, tmp_path, capsys):
    address, env = ray_instance
    seeds = "1-4"
    assert cli_main(["sweep", "hover-wind", "--seeds", seeds, "--workers", "2", "--out", str(tmp_path / "pool")]) == 0
    pool = capsys.readouterr().out
    on_ray = _cli(env, "sweep", "hover-wind", "--seeds", seeds, "--ray", address, "--out", str(tmp_path / "ray"))
    assert on_ray.returncode == 0, on_ray.stderr
    assert _table(on_ray.stdout) == _table(pool)
    assert f"on Ray at {address}: " in on_ray.stdout and "on a process pool of 2: " in pool
    for name in ("sweep.csv", "sweep.json"):
        assert (tmp_path / "ray" / name).read_bytes() == (tmp_path / "pool" / name).read_bytes()
    summary = json.loads((tmp_path / "pool" / "sweep.json").read_text())
    assert summary["seeds"] == 4 and summary["passed"] == 3          # seed 4 drifts 0.62 m in its gusts
    assert summary["failures"] == {"drift": 1} and summary["failed_seeds"] == [4]
    assert summary["worst_seeds"][0]["seed"] == 4 and 0.5 < summary["tracking_error_m"]["worst"] < 1.0
    rows = list(csv.DictReader((tmp_path / "pool" / "sweep.csv").open()))
    assert [r["seed"] for r in rows] == [str(s) for s in range(1, 5)]
    assert all(0.0 < float(r["worst_est_error_m"]) < 1.0 and float(r["sim_s"]) > 8.0 for r in rows)
    assert "passed                3 of 4 (75.0 %)" in pool and "failures              drift 1" in pool


def test_train_several_seeds_on_ray_and_evaluate_on_ray(ray_instance, tmp_path):
    """Two tiny PPO runs as Ray tasks (``--ray auto``: the instance started here), each into its own folder,
    the seed-1 policy the same as one trained in this process; and the quick PID evaluation flown on Ray."""
    from flightstack.learning.train import load_config, train
    address, env = ray_instance
    config = (REPO / "models" / "train" / "ci_tiny.toml").read_text()
    for old, new in (("num_envs = 512", "num_envs = 32"), ("iterations = 60", "iterations = 2"),
                     ("num_envs = 64", "num_envs = 8")):
        assert old in config
        config = config.replace(old, new)
    path = tmp_path / "tiny.toml"
    path.write_text(config)
    done = _cli(env, "train", str(path), "--out", str(tmp_path / "runs"), "--seeds", "1-2", "--ray", "auto")
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["wrote", str(tmp_path / "runs" / "seed1" / "policy.pt"),
                                   "wrote", str(tmp_path / "runs" / "seed2" / "policy.pt")]
    torch.set_num_threads(1)
    here = train(load_config(path), tmp_path / "here", 1, progress=False)

    def weights(p: Path) -> dict:
        return torch.load(p, weights_only=False)["state_dict"]
    ray_1, ray_2, local_1 = (weights(p) for p in (tmp_path / "runs" / "seed1" / "policy.pt",
                                                   tmp_path / "runs" / "seed2" / "policy.pt", here))
    assert all(torch.equal(ray_1[k], local_1[k]) for k in local_1)
    assert not all(torch.equal(ray_2[k], local_1[k]) for k in local_1)

    on_ray = _cli(env, "evaluate", "--controllers", "pid", "--quick", "--throws", "1", "--out", str(tmp_path / "eval"),
                  "--ray", address)
    assert on_ray.returncode == 0, on_ray.stderr
    pid, = csv.DictReader((tmp_path / "eval" / "summary.csv").open())
    assert pid["throws"] == "1" and pid["handed_back"] == "0" and 0.0 < float(pid["hover_rms_est_m"]) < 0.2
    assert 0.5 < float(pid["step_rise_s"]) < 3.0 and 0.0 < float(pid["circuit_mah"]) < 50.0


def test_train_takes_seed_or_seeds_not_both(tmp_path, capsys):
    config = str(REPO / "models" / "train" / "ci_tiny.toml")
    assert cli_main(["train", config, "--out", str(tmp_path), "--seed", "1", "--seeds", "1-3"]) == 2
    assert "give --seed or --seeds, not both" in capsys.readouterr().err and not any(tmp_path.iterdir())


def test_a_user_scenario_file_on_the_pool_with_an_error_kept_as_a_failure(tmp_path, capsys, monkeypatch):
    scenario = tmp_path / "my_scenarios.py"
    scenario.write_text(
        "from sitl.sweep_scenarios import Outcome, hover_wind\n\n"
        "def calm_or_odd(seed):\n"
        "    if seed == 3:\n"
        "        raise RuntimeError('no flight on seed 3')\n"
        "    if seed % 2:\n"
        "        return {'passed': False, 'failure': 'odd', 'worst_error_m': float(seed)}\n"
        "    return hover_wind(seed)\n")
    monkeypatch.chdir(tmp_path)                      # a relative FILE.py, found by the spawned workers too
    assert cli_main(["sweep", "my_scenarios.py:calm_or_odd", "--seeds", "1,2,3,5", "--workers", "2",
                     "--out", "out"]) == 0
    summary = json.loads((tmp_path / "out" / "sweep.json").read_text())
    assert summary["failures"] == {"error": 1, "odd": 2} and summary["failed_seeds"] == [1, 3, 5]
    assert [w["seed"] for w in summary["worst_seeds"]] == [5, 1, 2]  # seed 3 never tracked: no error figure
    rows = {int(r["seed"]): r for r in csv.DictReader((tmp_path / "out" / "sweep.csv").open())}
    assert rows[3]["detail"] == "RuntimeError: no flight on seed 3" and rows[2]["passed"] == "True"
    out = capsys.readouterr().out
    assert "failures              error 1, odd 2" in out
    assert cli_main(["sweep", "my_scenarios.py:missing", "--seeds", "1"]) == 2
    assert cli_main(["sweep", "no-such-scenario", "--seeds", "1"]) == 2
    assert "unknown scenario 'no-such-scenario'" in capsys.readouterr().err


@pytest.mark.parametrize("name, seed, passed, failure", [
    ("square-mission", 1, True, ""),
    ("throw", 2, True, ""),
    ("plane-circuit", 2, True, ""),
])
def test_built_in_scenarios_fly_their_seed(name, seed, passed, failure):
    torch.set_num_threads(1)
    outcome = SCENARIOS[name](seed)
    assert (outcome.passed, outcome.failure) == (passed, failure)
    assert outcome.sim_s > 10.0 and 0.0 < outcome.worst_est_error_m < 2.0
    assert 0.0 < outcome.worst_error_m < (30.0 if name == "plane-circuit" else 3.0)


def test_distance_to_the_route():
    route = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    assert distance_to_route_m(np.array([5.0, -3.0]), route) == pytest.approx(3.0)
    assert distance_to_route_m(np.array([2.0, 5.0]), route) == pytest.approx(2.0)   # nearest: the closing leg
    assert distance_to_route_m(np.array([13.0, 14.0]), route) == pytest.approx(5.0)  # past a corner


def test_seed_lists():
    assert parse_seeds("1-5") == [1, 2, 3, 4, 5] and parse_seeds("1,5,9") == [1, 5, 9]
    assert parse_seeds(" 3-4, 10 ,0") == [3, 4, 10, 0] and len(parse_seeds("1-1000")) == 1000
    for bad in ("", "a", "5-3", "1,1", "1-3,2", "-2", "1.5", "1-"):
        with pytest.raises(ValueError):
            parse_seeds(bad)


def test_which_ray_addresses_are_loopback(monkeypatch):
    assert is_loopback("127.0.0.1:6379") and is_loopback("localhost:6379") and is_loopback("[::1]:6379")
    assert not is_loopback("10.0.0.7:6379") and not is_loopback("head.example:6379")
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:5555")
    assert bootstrap_address("auto") == "127.0.0.1:5555" and bootstrap_address("10.0.0.7:1") == "10.0.0.7:1"


def test_without_ray_installed_the_error_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)          # what `import ray` does where it is not installed
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "1")
    with pytest.raises(RayUnavailable, match=INSTALL_HINT.replace("[", r"\[").replace("]", r"\]")):
        connect("auto")
    assert os.environ["RAY_USAGE_STATS_ENABLED"] == "0"   # turned off before anything of Ray is imported
