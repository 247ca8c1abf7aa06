"""Policy inference cost per call, as the autopilot loop makes it: one observation in, one action out.

    python bench/bench_policy.py [--repeat 7] [--number 2000]

Prints one table from one run on this machine. Each section is a function returning rows; the timings are
``timeit`` best-of-``--repeat`` over ``--number`` calls, torch and onnxruntime on one thread.

* ``64-64 MLP``: a random-init 64-64 tanh policy on the ``position_v1`` observation (22 → 4), exported by
  ``flightstack export``'s functions to every target: torch eager (``Policy.act``, numpy in and out, as the
  runtime calls it), TorchScript, ONNX Runtime, and the C99 export compiled with ``cc -O2`` — called through
  ctypes from Python, and timed inside C over a loop (the cost on a flight controller's CPU, less its clock).
"""

from __future__ import annotations

import argparse
import ctypes
import shutil
import subprocess
import tempfile
import timeit
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnxruntime
import torch

from flightstack.policy import load_policy, save_policy
from flightstack.policy.export_c import c_identifier, export_c
from flightstack.policy.export_onnx import INPUT, OUTPUT, export_onnx
from flightstack.policy.export_torchscript import export_torchscript
from flightstack.policy.mlp import Mlp
from flightstack.policy.observations import BUILDERS
from flightstack.policy.policy_file import make_card

GOAL_PYTHON_US, GOAL_C_US = 20.0, 2.0

# Times `n` calls of the policy inside C (CLOCK_MONOTONIC), nudging the observation so no call is hoisted.
C_TIMER = """
#define _POSIX_C_SOURCE 199309L
#include <time.h>
#include "{header}"

double bench_policy_ns(long n, float *obs)
{{
    float action[{macro}_ACTION_SIZE];
    volatile float sink = 0.0f;
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (long k = 0; k < n; ++k) {{
        obs[0] += 1e-7f;
        {name}_policy(obs, action);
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
    us_per_call: float
    goal_us: float | None = None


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
        rows = [Row("torch eager (Policy.act)", best_us(lambda: policy.act(obs), repeat, number), GOAL_PYTHON_US)]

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

        header, source = export_c(card, net, folder / "policy")
        name = c_identifier(card["name"])
        (folder / "timer.c").write_text(C_TIMER.format(header=header.name, macro=name.upper(), name=name))
        cc = shutil.which("cc") or shutil.which("gcc")
        if cc is None:
            raise SystemExit("bench_policy: no C compiler (cc or gcc) on PATH")
        lib = folder / "libpolicy.so"
        subprocess.run([cc, "-std=c99", "-O2", "-shared", "-fPIC", "-o", str(lib), str(source),
                        str(folder / "timer.c"), "-lm"], check=True)
        c_lib = ctypes.CDLL(str(lib))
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
    return rows


# One section per question; the RAPTOR policy and the whole-stack real-time factor (policy flying vs PID)
# are further sections of this list, each a function (repeat, number) -> rows.
SECTIONS: list[tuple[str, Callable[[int, int], list[Row]]]] = [
    ("64-64 MLP, one observation (22 → 4)", mlp_inference_rows),
]


def print_table(title: str, rows: list[Row]) -> None:
    print(f"\n{title}")
    print(f"  {'':30s} {'µs/call':>9s} {'goal':>8s}")
    for r in rows:
        goal = "" if r.goal_us is None else f"≤ {r.goal_us:g}" + (" ok" if r.us_per_call <= r.goal_us else " MISS")
        print(f"  {r.what:30s} {r.us_per_call:9.2f} {goal:>8s}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="timeit repeats; the best is reported")
    parser.add_argument("--number", type=int, default=2000, help="calls per repeat")
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, onnxruntime {onnxruntime.__version__}, 1 thread")
    for title, section in SECTIONS:
        print_table(title, section(args.repeat, args.number))


if __name__ == "__main__":
    main()
