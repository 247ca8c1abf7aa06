"""``flightstack`` command line. The one place where the autopilot and the simulator are composed:
``sitl`` is imported only when a subcommand that flies or reads the simulator runs (``sitl``, ``corpus``,
``evaluate``, ``sweep``, and ``sysid`` for the MJCF's figures it prints beside the identified ones)."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

import flightstack

VEHICLES = ("quad", "plane")
EXPORT_TARGETS = ("torchscript", "onnx", "c")     # flightstack.policy.export.TARGETS, without importing torch
EVALUATE_CONTROLLERS = ("policy", "pid", "raptor")   # sitl.evaluate.CONTROLLERS, without importing the simulator
SWEEP_SCENARIOS = ("hover-wind", "square-mission", "throw", "plane-circuit")   # sitl.sweep_scenarios.SCENARIOS
RAY_HELP = "run on a Ray cluster: auto (the one started here with `ray start`) or its head's HOST:PORT"


def _home(text: str) -> tuple[float, ...]:
    """LAT,LON,ALT_M[,HEADING_DEG] (the heading: which way the vehicle, a plane on its runway, points)."""
    try:
        values = tuple(float(v) for v in text.split(","))
        if len(values) not in (3, 4):
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT_M[,HEADING_DEG] (e.g. 47.3977,8.5456,488,90), "
                                         f"got {text!r}") from None
    lat, lon, alt = values[:3]
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and -500 <= alt <= 9000):
        raise argparse.ArgumentTypeError(f"home {text!r} out of range (lat ±90, lon ±180, alt -500…9000 m)")
    if len(values) == 4 and not -360 <= values[3] <= 360:
        raise argparse.ArgumentTypeError(f"heading {values[3]} out of range (-360…360 deg)")
    return values


def _wind(text: str) -> tuple[float, float, float]:
    try:
        parts = [float(v) for v in text.split(",")]
    except ValueError:
        parts = []
    if len(parts) not in (2, 3) or not all(math.isfinite(p) for p in parts):
        raise argparse.ArgumentTypeError(f"expected SPEED_MPS,DIR_DEG[,GUST_MPS], got {text!r}")
    speed, direction, gust = (*parts, 0.0)[:3]
    if speed < 0 or gust < 0 or speed > 50 or gust > 30:
        raise argparse.ArgumentTypeError("wind speed must be 0…50 m/s and gust 0…30 m/s")
    return speed, direction % 360.0, gust


def _non_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number ≥ 0, got {text!r}")
    return value


def _positive(text: str) -> float:
    value = _non_negative(text)
    if value == 0:
        raise argparse.ArgumentTypeError("must be greater than 0")
    return value


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError("must be at least 1")
    return value


def _seeds(text: str) -> list[int]:
    from flightstack.runs.seeds import parse_seeds
    try:
        return parse_seeds(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _controllers(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names or len(set(names)) != len(names) or any(n not in EVALUATE_CONTROLLERS for n in names):
        raise argparse.ArgumentTypeError(
            f"expected a comma list of distinct {', '.join(EVALUATE_CONTROLLERS)}, got {text!r}")
    return names


def _span(text: str) -> str:
    from flightstack.policy.span import parse_span_name
    try:
        parse_span_name(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _mavlink_url(text: str) -> str:
    from flightstack.mavlink.transport import parse_url
    try:
        return str(parse_url(text))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


#: options whose value is a comma list that may start with a minus sign (a home south or west of 0°)
_SIGNED_LIST_OPTIONS = ("--home", "--wind")


def _join_signed_lists(argv: list[str]) -> list[str]:
    """``--home -35.36,149.16,584`` as ``--home=-35.36,...``: argparse takes a word that starts with ``-`` and
    is not a plain number for an option, so the usual way of writing a southern or western home fails."""
    out: list[str] = []
    it = iter(argv)
    for word in it:
        if word in _SIGNED_LIST_OPTIONS:
            value = next(it, None)
            if value is not None and value.startswith("-") and "," in value:
                out.append(f"{word}={value}")
                continue
            out.append(word)
            if value is not None:
                out.append(value)
            continue
        out.append(word)
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flightstack", description=flightstack.__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"flightstack {flightstack.__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    s = sub.add_parser("sitl", help="run a simulated vehicle in lockstep with the autopilot")
    s.add_argument("--vehicle", choices=VEHICLES, default="quad", help="airframe to simulate")
    s.add_argument("--speedup", type=_non_negative, default=1.0,
                   help="1 = wall clock, N = N× faster, 0 = as fast as possible (always lockstep)")
    s.add_argument("--seed", type=int, default=0, help="seed of every noise source")
    s.add_argument("--home", type=_home, default=None, metavar="LAT,LON,ALT_M[,HEADING_DEG]",
                   help="home position (AMSL) and the heading the vehicle starts at (a plane: its runway)")
    s.add_argument("--launch", choices=("runway", "hand"), default="runway",
                   help="plane: start on the runway, or held by hand and thrown a moment after arming "
                        "(fly it with TKOFF_THR_MINACC > 0)")
    s.add_argument("--duration", type=_positive, default=None, metavar="S", help="stop after S sim seconds")
    s.add_argument("--log-dir", default="logs", metavar="DIR",
                   help="folder for this run's flight log (a timestamped subfolder is made)")
    s.add_argument("--no-log", action="store_true", help="write no flight log")
    s.add_argument("--wind", type=_wind, default=None, metavar="SPEED_MPS,DIR_DEG[,GUST_MPS]",
                   help="steady wind from DIR_DEG (0 = from the north) plus gusts")
    s.add_argument("--state", choices=("ekf", "truth"), default="ekf",
                   help="what the controllers fly on: the autopilot's estimate or (debugging) ground truth")
    s.add_argument("--params", default=None, metavar="FILE", help="parameter file (.parm), loaded and saved")
    s.add_argument("--mavlink", action="append", type=_mavlink_url, default=None, metavar="URL",
                   help="MAVLink link: udpout:HOST:PORT, udpin:HOST:PORT or tcpin:HOST:PORT (repeatable; "
                        "default udpout:127.0.0.1:14550 and udpout:127.0.0.1:14540, as PX4 SITL)")
    s.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing key: 64 hex digits, 32 raw bytes, or a passphrase (MAVProxy's "
                        "'signing setup' key); state-changing messages must then be signed")
    s.add_argument("--policy", default=None, metavar="FILE",
                   help="neural policy file (flightstack-policy/1) loaded at start; it runs in shadow until "
                        "NN_ENABLE=1 (or --controller neural). 'raptor': the RAPTOR foundation policy "
                        "(pip install -e '.[raptor]')")
    s.add_argument("--policy-span", type=_span, default=None, metavar="FIRST..LAST",
                   help="refuse a policy file whose span is not this one (e.g. attitude..rate)")
    s.add_argument("--controller", choices=("pid", "neural"), default="pid",
                   help="what flies from boot: pid, or neural (NN_ENABLE starts at 1; without --policy, the "
                        "shipped default policy)")
    s.add_argument("--demo", action="store_true",
                   help="quad: fly a scripted takeoff to 10 m, hover and land; plane: take off, fly a circuit "
                        "and land (AUTO); the state is printed once a second")
    s.add_argument("--viewer", action="store_true",
                   help="open MuJoCo's interactive viewer on the vehicle (needs a display; the flight is the "
                        "same without it)")
    e = sub.add_parser("export", help="export a policy file for hardware: TorchScript, ONNX or C99 source")
    e.add_argument("policy", metavar="POLICY", help="policy file (.pt, flightstack-policy/1), or raptor for the RAPTOR foundation policy")
    e.add_argument("--to", required=True, choices=EXPORT_TARGETS, help="target format")
    e.add_argument("out", metavar="OUT", help="output file; for c the stem of OUT.h and OUT.c")
    c = sub.add_parser("corpus", help="fly the PID stack through seeded scenarios in the SITL, one log per flight")
    c.add_argument("--out", required=True, type=Path, help="folder for the flights' log folders and corpus.json")
    c.add_argument("--flights", type=int, default=10, help="number of flights (default 10)")
    c.add_argument("--seed", type=int, default=0, help="corpus seed: scenarios and every noise source")
    c.add_argument("--duration", type=float, default=20.0,
                   help="sim seconds per flight (default 20; identification flights, every 4th from the first, "
                        "fly their whole ~30 s manoeuvre)")
    c.add_argument("--workers", type=_count, default=1, help="flights run in parallel processes")
    c.add_argument("--ray", default=None, metavar="ADDRESS", help=RAY_HELP)
    y = sub.add_parser("sysid", help="identify the quadrotor model from flight logs or a dataset")
    y.add_argument("sources", metavar="DATASET_OR_LOGS", nargs="+", type=Path,
                   help="dataset files (flightstack dataset) and/or flight log folders (or folders of them); "
                        "flights in wind are skipped and spans with 'Disturbance:' events left out")
    y.add_argument("--json", type=Path, default=None, metavar="OUT", help="also write the figures as JSON")
    y.add_argument("--model", type=Path, default=None, metavar="OUT",
                   help="write the identified QuadModel (JSON) for flightstack train --model")
    y.add_argument("--mass-kg", type=float, default=None,
                   help="the vehicle's weighed mass (default: the MJCF's)")
    y.add_argument("--max-rotor-speed-radps", type=float, default=None,
                   help="top rotor speed, command 1 (default: the MJCF's)")
    y.add_argument("--arm-m", type=float, default=None,
                   help="arm length (default: the log's FRAME_ARM_M parameter, else the MJCF's)")
    t = sub.add_parser("train", help="train a policy (PPO in the batched simulator, or behaviour cloning)")
    t.add_argument("config", metavar="CONFIG", help="TOML training config, e.g. models/train/hover_position_mixer.toml")
    t.add_argument("--out", required=True, metavar="DIR", help="output folder: policy.pt, checkpoints, curves")
    t.add_argument("--resume", action="store_true", help="continue from the last checkpoint in DIR")
    t.add_argument("--seed", type=int, default=None, help="training seed (default: the config's seed, else 0)")
    t.add_argument("--seeds", type=_seeds, default=None, metavar="SEEDS",
                   help="train once per seed (e.g. 1-3), each into DIR/seed<N>, in parallel (--workers, --ray)")
    t.add_argument("--workers", type=_count, default=1, help="trainings run in parallel processes (with --seeds)")
    t.add_argument("--ray", default=None, metavar="ADDRESS", help=RAY_HELP)
    t.add_argument("--model", type=Path, default=None, metavar="FILE",
                   help="the vehicle to train on: a QuadModel JSON (flightstack sysid --model), instead of the "
                        "config's [model]")
    v = sub.add_parser("evaluate", help="fly a seeded scenario suite in the SITL: a policy, PID and RAPTOR side by side")
    v.add_argument("policy", nargs="?", default=None, metavar="POLICY",
                   help="policy file (.pt, flightstack-policy/1), or raptor; needed when --controllers has policy")
    v.add_argument("--controllers", type=_controllers, default=list(EVALUATE_CONTROLLERS), metavar="LIST",
                   help="comma list of policy, pid, raptor (default all three)")
    v.add_argument("--out", default="evaluation", metavar="DIR",
                   help="folder for summary.csv, throws.csv, evaluation.png")
    v.add_argument("--seed", type=int, default=1, help="first seed of the suite (flights and throws)")
    v.add_argument("--throws", type=_count, default=None, metavar="N",
                   help="random throws per controller (default 100, --quick 2)")
    v.add_argument("--quick", action="store_true", help="a tiny suite: one seed, short hovers, few throws")
    v.add_argument("--workers", type=_count, default=1, help="flights run in parallel processes")
    v.add_argument("--ray", default=None, metavar="ADDRESS", help=RAY_HELP)
    w = sub.add_parser("sweep", help="fly a seeded scenario once per seed (process pool or Ray) and tabulate it")
    w.add_argument("scenario", metavar="SCENARIO",
                   help=f"built-in ({', '.join(SWEEP_SCENARIOS)}) or FILE.py:FUNCTION, a function of the seed "
                        f"returning a sitl.sweep_scenarios.Outcome")
    w.add_argument("--seeds", required=True, type=_seeds, metavar="SEEDS", help="e.g. 1-1000 or 1,5,9")
    w.add_argument("--workers", type=_count, default=os.cpu_count() or 1,
                   help="processes on this machine (default: one per core)")
    w.add_argument("--ray", default=None, metavar="ADDRESS", help=RAY_HELP)
    w.add_argument("--out", type=Path, default=None, metavar="DIR", help="also write sweep.csv and sweep.json there")
    d = sub.add_parser("dataset", help="build a training dataset (one Parquet file) from flight logs, tlogs and "
                                          "PX4 ULogs")
    d.add_argument("logs", metavar="LOGS", nargs="+", type=Path,
                   help="flightstack log folders (or a folder of them, e.g. a corpus), MAVLink .tlog and "
                        "PX4 .ulg files")
    d.add_argument("--out", required=True, type=Path, help="the Parquet file to write")
    from flightstack.mission_cli import add_parser as add_mission_parser
    add_mission_parser(sub)
    from flightstack.log_export import add_parser as add_log_parser
    from flightstack.plots.cli import add_parser as add_plot_parser
    from flightstack.render.cli import add_parser as add_render_parser
    add_plot_parser(sub)
    add_render_parser(sub)
    add_log_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(_join_signed_lists(sys.argv[1:] if argv is None else argv))
    if args.command == "sitl":
        return _run_sitl(args)
    if args.command == "export":
        return _run_export(args)
    if args.command == "corpus":
        from sitl.corpus import run_corpus
        return run_corpus(args)
    if args.command == "train":
        from flightstack.learning.train import run_train
        return run_train(args)
    if args.command == "evaluate":
        from sitl.evaluate import run_evaluate
        return run_evaluate(args)
    if args.command == "sweep":
        from sitl.sweep import run_sweep_cli
        return run_sweep_cli(args)
    if args.command == "sysid":
        return _run_sysid(args)
    if args.command == "dataset":
        from flightstack.learning.dataset import run_dataset
        return run_dataset(args)
    if args.command == "mission":
        from flightstack.mission_cli import run_mission
        return run_mission(args)
    if args.command == "plot":
        from flightstack.plots.cli import run_plot
        return run_plot(args)
    if args.command == "render":
        from flightstack.render.cli import run_render
        return run_render(args)
    if args.command == "log":
        from flightstack.log_export import run_log
        return run_log(args)
    return 2


def _run_sitl(args: argparse.Namespace) -> int:
    from sitl.frontend import run_sitl        # the only import of the simulator from the autopilot package
    return run_sitl(args)


def _run_sysid(args: argparse.Namespace) -> int:
    from flightstack.learning.sysid_cli import run_sysid
    from sitl.quad_mujoco import QuadMujoco     # the MJCF's figures, printed beside the identified ones
    return run_sysid(args, QuadMujoco().params.quad_model())


def _run_export(args: argparse.Namespace) -> int:
    from flightstack.policy.export import export_policy
    from flightstack.policy.export_check import N_CHECK, ExportMismatch
    from flightstack.policy.policy_file import PolicyFileError
    try:
        done = export_policy(args.policy, args.to, args.out)
    except PolicyFileError as exc:
        print(f"flightstack export: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:
        print(f"flightstack export: --to {args.to} needs {exc.name or exc}: pip install 'flightstack[export]'",
              file=sys.stderr)
        return 1
    except (ExportMismatch, OSError, ValueError) as exc:
        print(f"flightstack export: {exc}", file=sys.stderr)
        return 1
    check = "" if done.max_error is None else (f" (agrees with torch to {done.max_error:.2g} on {N_CHECK} "
                                                f"random observations)")
    print(f"wrote {', '.join(map(str, done.paths))}{check}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
