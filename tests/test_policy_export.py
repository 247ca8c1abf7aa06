"""``flightstack export``: TorchScript, ONNX and C99 exports of a policy file compute what torch computes.

A small policy is made in the test (random-init 64-64 tanh MLP on the ``position_v1`` observation, four
motor commands, non-trivial normalisation and action scaling), saved as a policy file and exported by the
CLI in a subprocess. Each export is compared with the torch policy on 1,000 observations recorded in a
SITL flight (hover, then a 4 m move) from the estimator's state with the runtime's observation builder;
the C is compiled with the system compiler into a shared library called through ctypes.
"""

from __future__ import annotations

import ctypes
import json
import shutil
import subprocess
import sys

import numpy as np
import onnx
import onnxruntime
import pytest
import torch

from flightstack.autopilot import TRACE_COLUMNS
from flightstack.control.setpoints import PositionSetpoint
from flightstack.frames import quat_to_euler
from flightstack.policy import load_policy, save_policy
from flightstack.policy.export_c import c_float
from flightstack.policy.export_check import TOLERANCE, ExportMismatch, check_agrees, torch_actions
from flightstack.policy.mlp import Mlp
from flightstack.policy.observations import BUILDERS
from flightstack.policy.span import ACTION_NAMES
from scenario import fly_to_hover, make_sim

N_OBS = 1000
POLICY_RATE_HZ = 100.0
SP_POS = slice(TRACE_COLUMNS.index("sp_pos_n_m"), TRACE_COLUMNS.index("sp_pos_d_m") + 1)
MOTORS = slice(TRACE_COLUMNS.index("motor_0"), TRACE_COLUMNS.index("motor_3") + 1)
C_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-shared", "-fPIC"]


def make_card(n_obs: int) -> dict:
    builder, names = BUILDERS["position_v1"], list(ACTION_NAMES["motors"])
    rng = np.random.default_rng(7)
    return {
        "name": "export test 64x64", "vehicle": "quad", "span": ["position", "mixer"], "output": "motors",
        "observation": {"builder": builder.name, "size": n_obs, "names": builder.names(names)},
        "obs_mean": rng.normal(0.0, 0.3, n_obs).tolist(), "obs_std": rng.uniform(0.2, 3.0, n_obs).tolist(),
        "action": {"size": 4, "names": names, "scale": [0.40, 0.45, 0.50, 0.35], "offset": [0.55, 0.50, 0.60, 0.45]},
        "rate_hz": POLICY_RATE_HZ,
        "architecture": {"type": "mlp", "hidden": [64, 64], "activation": "tanh", "output_activation": "tanh"},
        "provenance": {"trainer": "none: random initialisation in tests/test_policy_export.py", "seed": 3},
    }


@pytest.fixture(scope="module")
def policy_path(tmp_path_factory):
    n_obs = BUILDERS["position_v1"].size(4)
    torch.manual_seed(3)
    path = tmp_path_factory.mktemp("policy") / "policy.pt"
    save_policy(path, make_card(n_obs), Mlp(n_obs, 4, [64, 64]))
    return path


@pytest.fixture(scope="module")
def policy(policy_path):
    return load_policy(policy_path)


@pytest.fixture(scope="module")
def recorded_obs() -> np.ndarray:
    """1,000 observations at the policy's 100 Hz from a SITL flight on the estimator's state: GUIDED hover at
    10 m, then a 4 m move north-east; position setpoint from the autopilot's trace, yaw setpoint held at
    the take-off heading, previous action = the motor commands of the step before."""
    builder = BUILDERS["position_v1"]
    with make_sim(seed=4) as sim:
        fly_to_hover(sim, settle_s=1.0)
        ap = sim.autopilot
        yaw_sp_rad = float(quat_to_euler(ap.state.quat)[2])
        assert sim.goto(3.0, 3.0, ap.home_ned_m[2] - 10.0).ok
        every = round(1e6 / POLICY_RATE_HZ / sim.dt_us)
        obs = []
        while len(obs) < N_OBS:
            prev_motors = ap.trace[MOTORS].copy()
            for _ in range(every):
                sim.step()
            sp = PositionSetpoint(ap.trace[SP_POS].copy(), yaw_sp_rad)
            obs.append(builder.build(ap.state, sp, prev_motors))
    obs = np.array(obs, dtype=np.float32)
    assert np.isfinite(obs).all() and np.ptp(obs[:, 12:15], axis=0).max() > 1.0   # the move shows in vel_err
    return obs


def export(policy_path, target: str, out) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flightstack.cli", "export", str(policy_path), "--to", target,
                           str(out)], capture_output=True, text=True, timeout=120)


def assert_close(got: np.ndarray, policy, obs: np.ndarray, what: str) -> None:
    want = torch_actions(policy.net, obs)
    assert got.shape == want.shape == (len(obs), 4)
    err = np.abs(got.astype(np.float64) - want).max()
    assert err <= TOLERANCE, f"{what}: max |Δaction| {err:.3g} > {TOLERANCE:g} over {len(obs)} observations"


def test_torchscript_export_matches_torch(policy_path, policy, recorded_obs, tmp_path):
    out = tmp_path / "policy.torchscript"
    done = export(policy_path, "torchscript", out)
    assert done.returncode == 0, done.stderr
    extra = {"card.json": ""}
    module = torch.jit.load(str(out), _extra_files=extra)
    assert json.loads(extra["card.json"]) == policy.card
    with torch.inference_mode():
        got = module(torch.from_numpy(recorded_obs)).numpy()
    assert_close(got, policy, recorded_obs, "TorchScript")


def test_onnx_export_matches_torch(policy_path, policy, recorded_obs, tmp_path):
    out = tmp_path / "policy.onnx"
    done = export(policy_path, "onnx", out)
    assert done.returncode == 0, done.stderr
    assert "agrees with torch" in done.stdout
    model = onnx.load(str(out))
    onnx.checker.check_model(model, full_check=True)
    assert json.loads({p.key: p.value for p in model.metadata_props}["card.json"]) == policy.card
    session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    got = session.run(["action"], {"obs": recorded_obs})[0]
    assert_close(got, policy, recorded_obs, "onnxruntime")


def compile_shared(source, lib) -> None:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.fail("no C compiler: neither cc nor gcc is on PATH (install gcc; the C export must be compiled)")
    done = subprocess.run([cc, *C_FLAGS, "-o", str(lib), str(source), "-lm"], capture_output=True, text=True)
    assert done.returncode == 0, f"the exported C does not compile cleanly:\n{done.stderr}"


def test_c_export_compiles_and_matches_torch(policy_path, policy, recorded_obs, tmp_path):
    done = export(policy_path, "c", tmp_path / "hover_nn")
    assert done.returncode == 0, done.stderr
    header = (tmp_path / "hover_nn.h").read_text()
    assert "#define EXPORT_TEST_64X64_OBS_SIZE 22" in header and "#define EXPORT_TEST_64X64_ACTION_SIZE 4" in header
    assert "void export_test_64x64_policy(const float obs[EXPORT_TEST_64X64_OBS_SIZE]" in header
    assert "static const float w1[64][64]" in (tmp_path / "hover_nn.c").read_text()
    lib_path = tmp_path / "libhover_nn.so"
    compile_shared(tmp_path / "hover_nn.c", lib_path)
    fn = ctypes.CDLL(str(lib_path)).export_test_64x64_policy
    fn.argtypes = [ctypes.POINTER(ctypes.c_float), ctypes.POINTER(ctypes.c_float)]
    fn.restype = None
    got = np.zeros((len(recorded_obs), 4), dtype=np.float32)
    obs = np.ascontiguousarray(recorded_obs)
    f32p = ctypes.POINTER(ctypes.c_float)
    for i in range(len(obs)):
        fn(obs[i].ctypes.data_as(f32p), got[i].ctypes.data_as(f32p))
    assert_close(got, policy, recorded_obs, "compiled C")


def test_c_float_literals_round_trip_float32():
    bits = np.random.default_rng(0).integers(0, 2**32, 20000, dtype=np.uint64).astype(np.uint32)
    values = bits.view(np.float32)
    values = values[np.isfinite(values)]
    back = np.array([np.float32(c_float(v)[:-1]) for v in values], dtype=np.float32)
    assert np.array_equal(back.view(np.uint32), values.view(np.uint32))
    assert c_float(1.0) == "1.0f" and c_float(-0.0) == "-0.0f" and c_float(0.1) == "0.100000001f"


def test_export_check_refuses_a_disagreeing_artifact(policy):
    run = lambda obs: torch_actions(policy.net, obs) + 2 * TOLERANCE   # noqa: E731
    with pytest.raises(ExportMismatch, match="differs from torch"):
        check_agrees("a broken export", policy.net, run, policy.card)


def test_bad_policy_files_and_targets_exit_2(policy_path, tmp_path):
    missing = export(tmp_path / "nope.pt", "c", tmp_path / "x")
    assert missing.returncode == 2 and "no such file" in missing.stderr
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(policy_path.read_bytes()[:2000])
    bad = export(truncated, "onnx", tmp_path / "x.onnx")
    assert bad.returncode == 2 and "corrupt" in bad.stderr and "Traceback" not in bad.stderr
    unknown = export(policy_path, "tflite", tmp_path / "x")
    assert unknown.returncode == 2 and "invalid choice: 'tflite'" in unknown.stderr
    assert not list(tmp_path.glob("x*"))
