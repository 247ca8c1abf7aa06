"""``flightstack export``: TorchScript, ONNX and C99 exports of a policy file compute what torch computes.

A small policy is made in the test (random-init 64-64 tanh MLP on the ``position_v1`` observation, four
motor commands, non-trivial normalisation and action scaling), saved as a policy file and exported by the
CLI in a subprocess. Each export is compared with the torch policy on 1,000 observations recorded in a
SITL flight log (the policy in shadow while PID hovers, then moves 4 m: the runtime's own observations of
the estimator's state); the C is compiled with the system compiler into a shared library called through ctypes.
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

from flightstack.logs.flight_log import read_flight_log
from flightstack.policy import load_policy, save_policy
from flightstack.policy.export_c import c_float, c_identifier, export_c
from flightstack.policy.export_check import (TOLERANCE, TORCHSCRIPT_TOLERANCE, ExportMismatch, check_agrees,
                                             random_observations, torch_actions)
from flightstack.policy.mlp import Mlp
from flightstack.policy.observations import BUILDERS
from flightstack.policy.policy_file import make_card, policy_net
from flightstack.policy.sources import RAPTOR
from scenario import fly_to_hover, make_sim

N_OBS = 1000
POLICY_RATE_HZ = 100.0
C_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-shared", "-fPIC"]


@pytest.fixture(scope="module")
def policy_path(tmp_path_factory):
    rng = np.random.default_rng(7)
    n_obs = BUILDERS["position_v1"].size(4)
    card = make_card("export test 64x64", "position..mixer", "motors", rate_hz=POLICY_RATE_HZ,
                     obs_mean=rng.normal(0.0, 0.3, n_obs), obs_std=rng.uniform(0.2, 3.0, n_obs),
                     scale=[0.40, 0.45, 0.50, 0.35], offset=[0.55, 0.50, 0.60, 0.45],
                     provenance={"trainer": "none: random initialisation in tests/test_policy_export.py"})
    torch.manual_seed(3)
    path = tmp_path_factory.mktemp("policy") / "policy.pt"
    save_policy(path, card, Mlp(n_obs, 4, [64, 64]))
    return path


@pytest.fixture(scope="module")
def policy(policy_path):
    return load_policy(policy_path)


@pytest.fixture(scope="module")
def recorded_obs(policy_path, tmp_path_factory) -> np.ndarray:
    """1,000 observations from a SITL flight log: the policy runs in shadow (PID flies, the policy is fed
    every observation at its 100 Hz and the log records them) through a GUIDED hover at 10 m and a 4 m
    move north-east; the observations are the log's nn_obs columns of the steps the policy ran."""
    log_dir = tmp_path_factory.mktemp("flight")
    with make_sim(seed=4, policy_path=policy_path, log_dir=log_dir) as sim:
        fly_to_hover(sim, settle_s=1.0)
        assert sim.goto(3.0, 3.0, sim.autopilot.home_ned_m[2] - 10.0).ok
        sim.run_for(N_OBS / POLICY_RATE_HZ + 0.1)
    table = read_flight_log(log_dir).table
    n_obs = BUILDERS["position_v1"].size(4)
    ran = np.asarray(table.column("nn_called")) == 1
    obs = np.column_stack([np.asarray(table.column(f"nn_obs_{i}"))[ran] for i in range(n_obs)])[-N_OBS:]
    obs = obs.astype(np.float32)                    # what the runtime feeds the network
    assert obs.shape == (N_OBS, n_obs) and np.isfinite(obs).all()
    assert np.ptp(obs[:, 9:15], axis=0).max() > 0.3       # the move shows in the position/velocity errors
    return obs


def export(policy_path, target: str, out) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flightstack.cli", "export", str(policy_path), "--to", target,
                           str(out)], capture_output=True, text=True, timeout=120)


def assert_close(got: np.ndarray, policy, obs: np.ndarray, what: str, tolerance: float = TOLERANCE) -> None:
    want = torch_actions(policy.net, obs)
    assert got.shape == want.shape == (len(obs), 4)
    err = np.abs(got.astype(np.float64) - want).max()
    print(f"{what}: max |Δaction| {err:.3g} over {len(obs)} recorded observations")
    assert err <= tolerance, f"{what}: max |Δaction| {err:.3g} > {tolerance:g} over {len(obs)} observations"


@pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")
def test_torchscript_export_matches_torch(policy_path, policy, recorded_obs, tmp_path):
    out = tmp_path / "policy.torchscript"
    done = export(policy_path, "torchscript", out)
    assert done.returncode == 0, done.stderr
    extra = {"card.json": ""}
    module = torch.jit.load(str(out), _extra_files=extra)
    assert json.loads(extra["card.json"]) == policy.card
    with torch.inference_mode():
        got = module(torch.from_numpy(recorded_obs)).numpy()
    assert_close(got, policy, recorded_obs, "TorchScript", TORCHSCRIPT_TOLERANCE)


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
    assert "static const float w0[22][64]" in (tmp_path / "hover_nn.c").read_text()   # transposed: [in][out]
    lib_path = tmp_path / "libhover_nn.so"
    compile_shared(tmp_path / "hover_nn.c", lib_path)
    got = load_c_policy(lib_path, "export_test_64x64")(recorded_obs)
    assert_close(got, policy, recorded_obs, "compiled C")


def load_c_policy(lib_path, name: str):
    fn = getattr(ctypes.CDLL(str(lib_path)), f"{name}_policy")
    fn.argtypes = [ctypes.POINTER(ctypes.c_float), ctypes.POINTER(ctypes.c_float)]
    fn.restype = None
    f32p = ctypes.POINTER(ctypes.c_float)

    def run(obs: np.ndarray) -> np.ndarray:
        obs = np.ascontiguousarray(obs, dtype=np.float32)
        out = np.zeros((len(obs), 4), dtype=np.float32)
        for i in range(len(obs)):
            fn(obs[i].ctypes.data_as(f32p), out[i].ctypes.data_as(f32p))
        return out
    return run


@pytest.mark.parametrize("activation", ["relu", "elu"])
def test_c_export_of_other_activations_matches_torch(activation, tmp_path):
    card = make_card(f"act {activation}", "attitude..rate", "torque_thrust", hidden=(16, 16),
                     activation=activation, output_activation="none", scale=[0.1, 0.1, 0.05, 0.6],
                     offset=[0.0, 0.0, 0.0, 0.3])
    torch.manual_seed(5)
    policy = policy_net(card, Mlp(card["observation"]["size"], 4, [16, 16], activation, "none")).eval()
    _, source = export_c(card, policy, tmp_path / "act")
    compile_shared(source, tmp_path / "libact.so")
    obs = random_observations(card, 200, seed=1)
    err = np.abs(load_c_policy(tmp_path / "libact.so", c_identifier(card["name"]))(obs) - torch_actions(policy, obs))
    assert err.max() <= TOLERANCE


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


# --- RAPTOR (a GRU): the hidden state is an input and an output of every export ---------------------------

@pytest.fixture(scope="module")
def raptor():
    from flightstack.policy.raptor import load_raptor
    return load_raptor()


@pytest.fixture(scope="module")
def raptor_flight_obs(tmp_path_factory) -> np.ndarray:
    """1,000 consecutive raptor_v1 observations from a SITL flight log: RAPTOR in shadow through a GUIDED
    hover at 10 m and a 3 m move north-east on PID, engaged (NN_ENABLE 1) halfway, so the previous-action
    inputs are PID's commands first, then RAPTOR's own."""
    from flightstack.policy.raptor import load_raptor

    log_dir = tmp_path_factory.mktemp("raptor_flight")
    with make_sim(seed=4, policy=load_raptor(), log_dir=log_dir) as sim:
        fly_to_hover(sim, settle_s=1.0)
        assert sim.goto(3.0, 3.0, sim.autopilot.home_ned_m[2] - 10.0).ok
        sim.run_for(N_OBS / 2 / POLICY_RATE_HZ)
        sim.params.set("NN_ENABLE", 1, persist=False)
        sim.run_for(N_OBS / 2 / POLICY_RATE_HZ + 0.1)
        assert sim.autopilot.controller == "neural"
    table = read_flight_log(log_dir).table
    ran = np.asarray(table.column("nn_called")) == 1
    obs = np.column_stack([np.asarray(table.column(f"nn_obs_{i}"))[ran] for i in range(22)])[-N_OBS:]
    assert obs.shape == (N_OBS, 22) and np.isfinite(obs).all()
    assert np.ptp(obs[:, 12:15], axis=0).max() > 0.5 and np.ptp(obs[:, 18:], axis=0).min() > 0.1   # it moves
    return obs


def raptor_reference(raptor, obs: np.ndarray) -> np.ndarray:
    """The package's evaluate_step over ``obs`` as one flight from the initial hidden state."""
    raptor.reset()
    return np.array([raptor.act_reference(o) for o in obs])


def assert_raptor_close(got: np.ndarray, raptor, obs: np.ndarray, what: str, tolerance: float = TOLERANCE) -> None:
    want = raptor_reference(raptor, obs)
    assert got.shape == want.shape == (len(obs), 4)
    err = np.abs(got.astype(np.float64) - want).max()
    print(f"RAPTOR {what}: max |Δaction| {err:.3g} over a {len(obs)}-step recorded flight")
    assert err <= tolerance, f"RAPTOR {what}: max |Δaction| {err:.3g} > {tolerance:g}"


def raptor_example(raptor) -> tuple[np.ndarray, np.ndarray]:
    """The checkpoint's example, [500, 2, 22] observations in motor commands, and its [500, 2, 4] actions."""
    import h5py

    with h5py.File(raptor.path, "r") as f:
        obs, act = f["example"]["input"][()], f["example"]["output"][()]
    obs[..., 18:] = (obs[..., 18:] + 1.0) / 2.0
    return obs, 0.5 + 0.5 * np.clip(act, -1.0, 1.0)


def run_sequence(step, obs: np.ndarray, h0: np.ndarray) -> np.ndarray:
    """``step(obs [b, 22], h [b, H]) → (action, h')`` over the leading axis of ``obs`` [T, b, 22]."""
    h = np.repeat(np.asarray(h0, np.float32)[None], obs.shape[1], axis=0)
    out = []
    for o in obs.astype(np.float32):
        action, h = step(o, h)
        out.append(np.asarray(action))
    return np.array(out)


@pytest.mark.parametrize("target", ["torchscript", "onnx"])
def test_raptor_torchscript_and_onnx_exports_match_the_package(target, raptor, raptor_flight_obs, tmp_path):
    """`flightstack export raptor --to torchscript|onnx`: (obs, h) → (action, h'), equal to the package's
    evaluate_step over the recorded flight and over both sequences of the checkpoint's example run as one
    batch of two (to 1e-5, TorchScript to its own tolerance), the hidden state carried by the caller from
    the exported initial state."""
    out = tmp_path / f"raptor.{target}"
    done = export(RAPTOR, target, out)
    assert done.returncode == 0, done.stderr
    assert "agrees with torch" in done.stdout
    if target == "torchscript":
        extra = {"card.json": ""}
        module = torch.jit.load(str(out), _extra_files=extra)
        h0 = module.h0.numpy()

        def step(o, h):
            with torch.inference_mode():
                action, h_next = module(torch.from_numpy(o), torch.from_numpy(h))
            return action.numpy(), h_next.numpy()
        card = json.loads(extra["card.json"])
    else:
        model = onnx.load(str(out))
        onnx.checker.check_model(model, full_check=True)
        meta = {p.key: p.value for p in model.metadata_props}
        card, h0 = json.loads(meta["card.json"]), np.array(json.loads(meta["h0.json"]), np.float32)
        session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])

        def step(o, h):
            return session.run(["action", "h_next"], {"obs": o, "h": h})
    tolerance = TORCHSCRIPT_TOLERANCE if target == "torchscript" else TOLERANCE
    assert card == raptor.card
    np.testing.assert_array_equal(h0, raptor.model.layers[1].initial_hidden_state)
    got = run_sequence(step, raptor_flight_obs[:, None, :], h0)[:, 0]
    assert_raptor_close(got, raptor, raptor_flight_obs, target, tolerance)
    obs, want = raptor_example(raptor)
    np.testing.assert_allclose(run_sequence(step, obs, h0), want, atol=tolerance, rtol=0)


def test_raptor_c_export_compiles_and_matches_the_package(raptor, raptor_flight_obs, tmp_path):
    """`flightstack export raptor --to c`: C99 that compiles warning-free; raptor_reset + raptor_policy
    (the hidden state in a caller-owned float[16]) equal the package's evaluate_step to 1e-5 over the
    1,000-step recorded flight, and again after raptor_reset."""
    stem = tmp_path / "raptor"
    done = export(RAPTOR, "c", stem)
    assert done.returncode == 0, done.stderr
    header = (tmp_path / "raptor.h").read_text()
    assert "void raptor_policy(const float obs[RAPTOR_OBS_SIZE], float h[RAPTOR_HIDDEN_SIZE]," in header
    assert "#define RAPTOR_HIDDEN_SIZE 16" in header
    lib_path = tmp_path / "libraptor.so"
    compile_shared(tmp_path / "raptor.c", lib_path)
    lib = ctypes.CDLL(str(lib_path))
    f32p = ctypes.POINTER(ctypes.c_float)
    lib.raptor_policy.argtypes, lib.raptor_policy.restype = [f32p, f32p, f32p], None
    lib.raptor_reset.argtypes, lib.raptor_reset.restype = [f32p], None
    obs = np.ascontiguousarray(raptor_flight_obs, dtype=np.float32)
    h, action = np.zeros(16, np.float32), np.zeros(4, np.float32)
    for _ in range(2):
        lib.raptor_reset(h.ctypes.data_as(f32p))
        np.testing.assert_array_equal(h, raptor.model.layers[1].initial_hidden_state)
        got = []
        for o in obs:
            lib.raptor_policy(o.ctypes.data_as(f32p), h.ctypes.data_as(f32p), action.ctypes.data_as(f32p))
            got.append(action.copy())
        assert_raptor_close(np.array(got), raptor, raptor_flight_obs, "C99")


def test_recurrent_export_check_refuses_an_artifact_that_drops_the_hidden_state(raptor):
    """The check of a recurrent export runs one flight: an artifact that restarts from h0 every call (or is
    off by 2 × TOLERANCE) is refused; the torch twin itself passes."""
    from flightstack.policy.export_check import check_recurrent_agrees

    net = raptor.torch_net

    def twin(o, h):
        with torch.inference_mode():
            action, h_next = net(torch.from_numpy(o), torch.from_numpy(h))
        return action.numpy(), h_next.numpy()
    assert check_recurrent_agrees("the twin", net, twin, raptor.card) == 0.0
    for broken in (lambda o, h: twin(o, net.h0.numpy()[None]),
                   lambda o, h: (twin(o, h)[0] + 2 * TOLERANCE, twin(o, h)[1])):
        with pytest.raises(ExportMismatch, match="differs from torch"):
            check_recurrent_agrees("a broken export", net, broken, raptor.card)
