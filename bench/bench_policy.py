"""Policy inference cost per call and whole-stack speed with a policy, as the autopilot loop sees them.

    python bench/bench_policy.py [--repeat 7] [--number 2000] [--stack-repeat 5] [--hover-s 30]

Prints one table per section from one run on this machine; goals from issue 9: ≤ 20 µs a call in Python,
≤ 2 µs in C, the whole stack with the policy flying within 20 % of PID's speed.

* ``64-64 MLP``: a random-init 64-64 tanh policy on the ``position_v1`` observation (22 → 4), exported by
  ``flightstack export``'s functions to every target: torch eager (``Policy.act_torch``, numpy in and
  out), TorchScript, ONNX Runtime, the C99 export compiled with ``cc -O2`` — called through ctypes from
  Python, and timed inside C over a loop (the cost on a flight controller's CPU, less its clock) — and
  the runtime's in-loop path (``Policy.act``: the network's float32 numpy twin, ``NumpyPolicyNet``).
  ``timeit`` best-of-``--repeat`` over ``--number`` calls, torch and onnxruntime on one thread.
* ``RAPTOR`` (when ``foundation-policy`` is installed): the package's own numpy ``evaluate_step`` with the
  action map around it (``RaptorPolicy.act_reference``), the torch twin eager (``act_torch``), its
  TorchScript, ONNX and C99 exports with the hidden state as input and output (C: through ctypes and
  timed in C, as for the MLP), and the in-loop path
  ``RaptorPolicy.act`` (the float32 numpy twin, :class:`~flightstack.policy.raptor_net.NumpyRaptorNet`).
* ``whole stack``: the SITL (MuJoCo, sensors, EKF, autopilot; no MAVLink, no log) at speedup 0, a
  ``--hover-s`` GUIDED hover at 10 m on one seed, wall time of ``Simulation.run_for``: PID alone; a 64-64
  tanh ``attitude..rate`` policy in shadow; the same policy flying (engaged 1 s before the timing), with
  the numpy path and with torch eager in the loop; RAPTOR flying ``position..mixer`` when installed.
  The 64-64 policy's weights embed the PID's P terms (tanh in its small-signal range; see
  :func:`p_cascade_mlp`), so it holds the hover, and a 64-64 MLP costs the same whatever its weights.
  Modes are interleaved ``--stack-repeat`` times (each a fresh simulation of the same seed); the median
  and the best run are reported (the best is the least disturbed by other loads on a shared machine),
  with the CPU time of the simulating thread, which leaves out preemption but not contention. "in loop"
  is the median inference wall time of the policy's calls (``NeuralController.inference_s``) over 5 s
  flown after the timed hover: torch's long code path runs cache-cold between calls there, slower than
  in a tight ``timeit`` loop.
"""

from __future__ import annotations

import argparse
import ctypes
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnxruntime
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from policy_fixtures import p_cascade_weights  # noqa: E402  (the tests' P-cascade policy weights)
from scenario import fly_to_hover, make_sim  # noqa: E402  (the tests' SITL helpers)

from flightstack.params import default_store  # noqa: E402
from flightstack.policy import Policy, load_policy, save_policy  # noqa: E402
from flightstack.policy.export_c import c_identifier, export_c  # noqa: E402
from flightstack.policy.export_onnx import HIDDEN_INPUT, HIDDEN_OUTPUT, INPUT, OUTPUT, export_onnx  # noqa: E402
from flightstack.policy.export_torchscript import export_torchscript  # noqa: E402
from flightstack.policy.mlp import Mlp  # noqa: E402
from flightstack.policy.observations import BUILDERS  # noqa: E402
from flightstack.policy.policy_file import make_card, policy_net  # noqa: E402

GOAL_PYTHON_US, GOAL_C_US = 20.0, 2.0
GOAL_STACK_RATIO = 1.2              # whole stack, policy flying: µs per step ≤ 1.2 × PID's
IN_LOOP_S = 5.0                     # sim seconds over which the in-loop inference time is sampled

# Times `n` calls of the policy inside C (CLOCK_MONOTONIC), nudging the observation so no call is hoisted.
C_TIMER = """
#define _POSIX_C_SOURCE 199309L
#include <time.h>
#include "{header}"

double bench_policy_ns(long n, float *obs{state_param})
{{
    float action[{macro}_ACTION_SIZE];
    volatile float sink = 0.0f;
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (long k = 0; k < n; ++k) {{
        obs[0] += 1e-7f;
        {name}_policy(obs, {state_arg}action);
        sink += action[0];
    }}
    clock_gettime(CLOCK_MONOTONIC, &t1);
    (void)sink;
    return ((double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec)) / (double)n;
}}
"""


@dataclass(frozen=True)
class Row:
    what: str
    us_per_call: float | None                # None: not measured, ``note`` says why
    goal_us: float | None = None
    note: str = ""


def best_us(call: Callable[[], object], repeat: int, number: int) -> float:
    call()                                                    # warm-up (lazy init, first-call JIT)
    return min(timeit.repeat(call, repeat=repeat, number=number)) / number * 1e6


def _make_mlp_policy(folder: Path) -> Path:
    n = BUILDERS["position_v1"].size(4)
    rng = np.random.default_rng(0)
    card = make_card("bench mlp", "position..mixer", "motors", obs_mean=rng.normal(0, 0.3, n),
                     obs_std=rng.uniform(0.2, 3.0, n), scale=[0.5] * 4, offset=[0.5] * 4,
                     provenance={"trainer": "none: random initialisation in bench/bench_policy.py"})
    torch.manual_seed(0)
    path = folder / "bench_mlp.pt"
    save_policy(path, card, Mlp(n, 4, [64, 64]))
    return path


def mlp_inference_rows(repeat: int, number: int) -> list[Row]:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        policy = load_policy(_make_mlp_policy(folder))
        card, net = policy.card, policy.net
        obs = np.random.default_rng(1).normal(card["obs_mean"], card["obs_std"]).astype(np.float32)
        rows = [Row("torch eager (Policy.act_torch)", best_us(lambda: policy.act_torch(obs), repeat, number),
                    GOAL_PYTHON_US)]

        export_torchscript(card, net, folder / "p.torchscript")
        scripted = torch.jit.load(str(folder / "p.torchscript"))

        def torchscript_call():
            with torch.inference_mode():
                return scripted(torch.from_numpy(obs)).numpy()
        rows.append(Row("TorchScript", best_us(torchscript_call, repeat, number), GOAL_PYTHON_US))

        export_onnx(card, net, folder / "p.onnx")
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = options.inter_op_num_threads = 1
        session = onnxruntime.InferenceSession(str(folder / "p.onnx"), options, providers=["CPUExecutionProvider"])
        batch = obs[None, :]
        rows.append(Row("ONNX Runtime", best_us(lambda: session.run([OUTPUT], {INPUT: batch}), repeat, number),
                        GOAL_PYTHON_US))

        c_lib, name = _compile_c(card, net, folder)
        f32p = ctypes.POINTER(ctypes.c_float)
        fn = getattr(c_lib, f"{name}_policy")
        fn.argtypes, fn.restype = [f32p, f32p], None
        action = np.zeros(4, dtype=np.float32)
        obs_p, action_p = obs.ctypes.data_as(f32p), action.ctypes.data_as(f32p)
        rows.append(Row("C99 export via ctypes", best_us(lambda: fn(obs_p, action_p), repeat, number)))
        timer = c_lib.bench_policy_ns
        timer.argtypes, timer.restype = [ctypes.c_long, f32p], ctypes.c_double
        loop_obs = obs.copy()
        in_c_ns = min(timer(number * 10, loop_obs.ctypes.data_as(f32p)) for _ in range(repeat))
        rows.append(Row("C99 export, timed in C", in_c_ns / 1e3, GOAL_C_US))
        assert policy.numpy_net is not None
        rows.append(Row("in-loop path (Policy.act, numpy)", best_us(lambda: policy.act(obs), repeat, number),
                        GOAL_PYTHON_US))
    return rows


def _compile_c(card: dict, net: torch.nn.Module, folder: Path, recurrent: bool = False
               ) -> tuple[ctypes.CDLL, str]:
    """The policy's C99 export and :data:`C_TIMER` (for a recurrent export, the hidden state ``h``
    carried from call to call) compiled with ``cc -O3`` into one shared library, and the policy's C name."""
    header, source = export_c(card, net, folder / "policy")
    name = c_identifier(card["name"])
    state = {"state_param": ", float *h", "state_arg": "h, "} if recurrent else {"state_param": "", "state_arg": ""}
    (folder / "timer.c").write_text(C_TIMER.format(header=header.name, macro=name.upper(), name=name, **state))
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise SystemExit("bench_policy: no C compiler (cc or gcc) on PATH")
    lib = folder / "libpolicy.so"
    subprocess.run([cc, "-std=c99", "-O3", "-shared", "-fPIC", "-o", str(lib), str(source),
                    str(folder / "timer.c"), "-lm"], check=True)
    return ctypes.CDLL(str(lib)), name


def _load_raptor() -> tuple[Policy | None, str]:
    """RAPTOR, or None and why not (its module or the ``foundation-policy`` package missing)."""
    try:
        from flightstack.policy.raptor import load_raptor
        return load_raptor(), ""
    except (ImportError, ValueError) as exc:       # RaptorUnavailable is a ValueError
        return None, f"not installed ({exc})"


def raptor_rows(repeat: int, number: int) -> list[Row]:
    policy, why = _load_raptor()
    if policy is None:
        return [Row("in-loop path (RaptorPolicy.act)", None, note=why)]
    obs = np.zeros(policy.obs_size)
    obs[3:12] = np.eye(3).reshape(-1)                         # hovering: level, on target, motors at half
    obs[-4:] = 0.5
    obs32 = obs.astype(np.float32)
    policy.reset()
    rows = [Row("package evaluate_step (reference)", best_us(lambda: policy.act_reference(obs), repeat, number),
                GOAL_PYTHON_US),
            Row("torch eager (act_torch)", best_us(lambda: policy.act_torch(obs), repeat, number),
                GOAL_PYTHON_US)]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        card, net = policy.card, policy.torch_net
        export_torchscript(card, net, folder / "raptor.torchscript")
        scripted = torch.jit.load(str(folder / "raptor.torchscript"))
        obs_t, h_t = torch.from_numpy(obs32)[None], net.h0[None].clone()

        def torchscript_call():
            with torch.inference_mode():
                action, _ = scripted(obs_t, h_t)
                return action.numpy()
        rows.append(Row("TorchScript (obs, h → action, h')", best_us(torchscript_call, repeat, number),
                        GOAL_PYTHON_US))

        export_onnx(card, net, folder / "raptor.onnx")
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = options.inter_op_num_threads = 1
        session = onnxruntime.InferenceSession(str(folder / "raptor.onnx"), options,
                                               providers=["CPUExecutionProvider"])
        feed = {INPUT: obs32[None], HIDDEN_INPUT: net.h0.numpy()[None]}
        rows.append(Row("ONNX Runtime (obs, h → action, h')",
                        best_us(lambda: session.run([OUTPUT, HIDDEN_OUTPUT], feed), repeat, number), GOAL_PYTHON_US))

        c_lib, name = _compile_c(card, net, folder, recurrent=True)
        f32p = ctypes.POINTER(ctypes.c_float)
        fn, reset = getattr(c_lib, f"{name}_policy"), getattr(c_lib, f"{name}_reset")
        fn.argtypes, fn.restype, reset.argtypes, reset.restype = [f32p, f32p, f32p], None, [f32p], None
        h, action = np.zeros(net.hidden_size, dtype=np.float32), np.zeros(4, dtype=np.float32)
        obs_p, h_p, action_p = obs32.ctypes.data_as(f32p), h.ctypes.data_as(f32p), action.ctypes.data_as(f32p)
        reset(h_p)
        rows.append(Row("C99 export via ctypes", best_us(lambda: fn(obs_p, h_p, action_p), repeat, number)))
        timer = c_lib.bench_policy_ns
        timer.argtypes, timer.restype = [ctypes.c_long, f32p, f32p], ctypes.c_double
        loop_obs = obs32.copy()
        reset(h_p)
        in_c_ns = min(timer(number * 10, loop_obs.ctypes.data_as(f32p), h_p) for _ in range(repeat))
        rows.append(Row("C99 export, timed in C", in_c_ns / 1e3, GOAL_C_US))
    policy.reset()
    rows.append(Row("in-loop path (RaptorPolicy.act)", best_us(lambda: policy.act(obs), repeat, number),
                    GOAL_PYTHON_US))
    return rows


def p_cascade_mlp(eps: float = 0.01, seed: int = 0) -> Policy:
    """A 64-64 tanh ``attitude..rate`` policy that flies like the PID's P terms: ``action = W @ obs``
    (:func:`policy_fixtures.p_cascade_weights`) spread over dense random orthonormal layers,
    ``W₃ tanh(W₂ tanh(W₁ obs))`` with ``W₁ = ε U``, ``W₂ = ε Q``, ``W₃ = W Uᵀ Qᵀ / ε²``; at ε = 0.01 the
    hover's observations keep the tanh within 1e-4 of linear."""
    card = make_card("bench p-cascade 64-64", "attitude..rate", "torque_thrust", output_activation="none",
                     provenance={"trainer": "none: P gains embedded in bench/bench_policy.py"})
    w, _ = p_cascade_weights(default_store(), "attitude..rate")
    n = card["observation"]["size"]
    rng = np.random.default_rng(seed)
    u = np.linalg.qr(rng.normal(size=(64, 64)))[0][:, :n]
    q = np.linalg.qr(rng.normal(size=(64, 64)))[0]
    net = Mlp(n, 4, [64, 64], output_activation="none")
    with torch.no_grad():
        for layer, weight in zip(net.layers[::2], (eps * u, eps * q, w @ u.T @ q.T / eps ** 2)):
            layer.weight.copy_(torch.tensor(weight, dtype=torch.float32))
            layer.bias.zero_()
    return Policy(card, policy_net(card, net))


@dataclass(frozen=True)
class StackMode:
    name: str
    policy: Callable[[], Policy] | None      # None: PID alone
    fly: bool = False


@dataclass(frozen=True)
class StackRun:
    us_per_step: float                       # wall time per physics step
    cpu_us_per_step: float                   # this thread's CPU time per physics step (no preemption)
    step_us: float                           # sim time per physics step
    in_loop_us: float | None                 # median inference wall time of the policy's calls
    still_flying: bool


def _torch_eager(policy: Policy) -> Policy:
    policy.numpy_net = None                  # Policy.act falls back to the torch module
    return policy


def stack_modes() -> list[StackMode]:
    modes = [StackMode("PID", None), StackMode("64-64 in shadow", p_cascade_mlp),
             StackMode("64-64 flying", p_cascade_mlp, fly=True),
             StackMode("64-64 flying, torch eager", lambda: _torch_eager(p_cascade_mlp()), fly=True)]
    raptor, _ = _load_raptor()
    if raptor is not None:
        from flightstack.policy.raptor import load_raptor
        modes.append(StackMode("RAPTOR flying", load_raptor, fly=True))
    return modes


def stack_run(mode: StackMode, seed: int, hover_s: float) -> StackRun:
    with make_sim(seed=seed, policy=mode.policy() if mode.policy else None) as sim:
        ap = sim.autopilot
        fly_to_hover(sim, settle_s=1.0)
        if mode.fly:
            sim.params.set("NN_ENABLE", 1, persist=False)
            sim.run_for(1.0)
        engaged = ap.controller == ("neural" if mode.fly else "pid")
        t0, c0 = time.perf_counter(), time.thread_time()
        sim.run_for(hover_s)
        wall_s, cpu_s = time.perf_counter() - t0, time.thread_time() - c0
        still_flying = engaged and ap.controller == ("neural" if mode.fly else "pid")
        in_loop: list[float] = []
        if ap.nn is not None:
            sim.step_hooks.append(lambda s: in_loop.append(ap.nn.inference_s) if ap.nn.ran_at_us == ap.t_us else None)
            sim.run_for(IN_LOOP_S)
        steps = hover_s * 1e6 / sim.dt_us
        return StackRun(wall_s / steps * 1e6, cpu_s / steps * 1e6, sim.dt_us,
                        statistics.median(in_loop) * 1e6 if in_loop else None, still_flying)


def print_stack_table(repeat: int, hover_s: float, seed: int = 1) -> None:
    modes = stack_modes()
    runs: dict[str, list[StackRun]] = {m.name: [] for m in modes}
    for _ in range(repeat):                                  # interleaved: the machine's load drifts
        for m in modes:
            runs[m.name].append(stack_run(m, seed, hover_s))
    print(f"\nwhole stack, speedup 0, {hover_s:g} s GUIDED hover at 10 m, seed {seed}, {repeat} interleaved runs "
          f"per mode: wall µs per physics step, median and best; CPU: this thread's CPU time, best")
    print(f"  {'':27s} {'median':>7s} {'÷ PID':>6s} {'best':>7s} {'÷ PID':>6s} {'× real time':>11s} {'CPU':>7s} "
          f"{'÷ PID':>6s} {'in loop µs/call':>15s} {'goal ÷ PID':>11s}")
    pid = runs["PID"]
    pid_med, pid_best = statistics.median(r.us_per_step for r in pid), min(r.us_per_step for r in pid)
    pid_cpu = min(r.cpu_us_per_step for r in pid)
    for m in modes:
        rs = runs[m.name]
        med, best = statistics.median(r.us_per_step for r in rs), min(r.us_per_step for r in rs)
        cpu = min(r.cpu_us_per_step for r in rs)
        loop = [r.in_loop_us for r in rs if r.in_loop_us is not None]
        goal = ""
        if m.name == "64-64 flying":
            met = med <= GOAL_STACK_RATIO * pid_med and best <= GOAL_STACK_RATIO * pid_best
            goal = f"≤ {GOAL_STACK_RATIO:g}" + (" ok" if met else " MISS")
        flags = "" if all(r.still_flying for r in rs) else "  (fell back to PID in some runs!)"
        print(f"  {m.name:27s} {med:7.1f} {med / pid_med:6.2f} {best:7.1f} {best / pid_best:6.2f} "
              f"{rs[0].step_us / best:11.1f} {cpu:7.1f} {cpu / pid_cpu:6.2f} "
              f"{f'{statistics.median(loop):.1f}' if loop else '':>15s} {goal:>11s}{flags}")
    print("  every run, wall µs/step: " + "; ".join(
        f"{m.name} " + " ".join(f"{r.us_per_step:.0f}" for r in runs[m.name]) for m in modes))


SECTIONS: list[tuple[str, Callable[[int, int], list[Row]]]] = [
    ("64-64 MLP, one observation (22 → 4)", mlp_inference_rows),
    ("RAPTOR (foundation-policy, GRU 16), one observation (22 → 4)", raptor_rows),
]


def print_table(title: str, rows: list[Row]) -> None:
    print(f"\n{title}")
    print(f"  {'':34s} {'µs/call':>9s} {'goal':>8s}")
    for r in rows:
        if r.us_per_call is None:
            print(f"  {r.what:34s} {r.note}")
            continue
        goal = "" if r.goal_us is None else f"≤ {r.goal_us:g}" + (" ok" if r.us_per_call <= r.goal_us else " MISS")
        print(f"  {r.what:34s} {r.us_per_call:9.2f} {goal:>8s}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="timeit repeats; the best is reported")
    parser.add_argument("--number", type=int, default=2000, help="calls per repeat")
    parser.add_argument("--stack-repeat", type=int, default=5, help="interleaved whole-stack runs per mode")
    parser.add_argument("--hover-s", type=float, default=30.0, help="sim seconds of hover timed per run")
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, onnxruntime {onnxruntime.__version__}, numpy {np.__version__}, 1 thread")
    for title, section in SECTIONS:
        print_table(title, section(args.repeat, args.number))
    print_stack_table(args.stack_repeat, args.hover_s)


if __name__ == "__main__":
    main()
