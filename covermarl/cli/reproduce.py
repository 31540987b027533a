"""`covermarl reproduce`: the paper's Table 1 end to end (`covermarl.paper.table1`)."""

from __future__ import annotations

import argparse
import shlex
import sys

from covermarl.checks import output_dir, positive_int
from covermarl.config_io import ConfigError
from covermarl.paper.table1 import QUICK_EVAL_EPISODES, SETTINGS, ReproduceError, reproduce_table1
from covermarl.runs.sweep import ENGINES, SweepError

__all__ = ["add_arguments", "command_line", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `covermarl reproduce`."""
    parser.add_argument("target", choices=["table1"], help="what to reproduce")
    parser.add_argument(
        "--seeds", type=positive_int, default=None, help="training seeds per config (3; --quick: 1)"
    )
    parser.add_argument(
        "--episodes", type=positive_int, default=None, help="train.episodes override"
    )
    parser.add_argument(
        "--eval-episodes", type=positive_int, default=None, help="held-out episodes"
    )
    parser.add_argument(
        "--eval-seed",
        type=int,
        default=1,
        help="base seed of the table's held-out maps (must differ from the configs' eval.seed)",
    )
    parser.add_argument("--engine", choices=ENGINES, default="local")
    parser.add_argument("--address", default=None, help="Ray address (else RAY_ADDRESS)")
    parser.add_argument("--workers", type=positive_int, default=None, help="local pool size")
    parser.add_argument("--out", default="runs/table1", help="output folder")
    parser.add_argument("--quick", action="store_true", help="smoke budget: minutes on 2 cores")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--paper-dir", default=None, help="folder of the paper configs")
    parser.add_argument(
        "--settings", nargs="+", default=None, choices=SETTINGS, help="only these columns"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def command_line(args: argparse.Namespace) -> str:
    """The `covermarl reproduce ...` command equivalent to `args` (for the table's header)."""
    parts = ["covermarl", "reproduce", args.target]
    for flag, value in (
        ("--seeds", args.seeds),
        ("--episodes", args.episodes),
        ("--eval-episodes", args.eval_episodes),
        ("--eval-seed", args.eval_seed if args.eval_seed != 1 else None),
        ("--engine", args.engine if args.engine != "local" else None),
        ("--address", args.address),
        ("--workers", args.workers),
        ("--out", args.out),
        ("--paper-dir", args.paper_dir),
    ):
        if value is not None:
            parts += [flag, str(value)]
    if args.settings:
        parts += ["--settings", *args.settings]
    if args.quick:
        parts.append("--quick")
    for item in args.overrides:
        parts += ["--set", item]
    return " ".join(shlex.quote(p) for p in parts)


def run(args: argparse.Namespace) -> int:
    """`covermarl reproduce table1`; prints the table. 1 if a trial failed, 2 on bad input."""
    output_dir(args.out, "--out")
    quick = bool(args.quick)
    eval_episodes = args.eval_episodes or (QUICK_EVAL_EPISODES if quick else 50)
    try:
        result = reproduce_table1(
            args.out,
            seeds=args.seeds,
            episodes=args.episodes,
            eval_episodes=eval_episodes,
            eval_seed=args.eval_seed,
            engine=args.engine,
            workers=args.workers,
            address=args.address,
            quick=quick,
            overrides=args.overrides,
            paper_dir=args.paper_dir,
            progress=not args.no_progress,
            command=command_line(args),
            settings=args.settings,
        )
    except (ReproduceError, SweepError, ConfigError) as err:
        print(f"covermarl reproduce: error: {err}", file=sys.stderr)
        return 2
    print(result.path.read_text(), end="")
    print(f"written: {result.path}")
    return 1 if result.failed else 0
