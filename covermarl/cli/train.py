"""`covermarl train`: train a learner from a YAML config (`covermarl.training.off_policy`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from covermarl.algos.base import NonFiniteLossError
from covermarl.training.checkpoint import CheckpointError
from covermarl.training.config import ConfigError, load_experiment_config
from covermarl.training.off_policy import train

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """`covermarl train` options."""
    parser.add_argument("--config", help="experiment YAML (default: DIR/config.yaml on --resume)")
    parser.add_argument("--episodes", type=int, help="override train.episodes")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help="override a config value, e.g. --set algo.share_parameters=true (repeatable)",
    )  # fmt: skip
    parser.add_argument("--out", help="run folder (default runs/<config name>)")
    parser.add_argument("--resume", metavar="DIR", help="continue the run in DIR from last.pt")
    parser.add_argument("--device", choices=("cpu", "cuda"), help="override train.device")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--no-final-eval", action="store_true", help="skip the final evaluation")


def run(args: argparse.Namespace) -> int:
    """Entry point of `covermarl train`."""
    overrides = list(args.overrides)
    if args.device:
        overrides.append(f"train.device={args.device}")
    if args.resume:
        out = Path(args.resume)
        cfg_path = args.config or out / "config.yaml"
    else:
        if not args.config:
            print("covermarl train: --config is required (or --resume DIR)")
            return 2
        cfg_path = args.config
        out = Path(args.out) if args.out else Path("runs") / Path(args.config).stem
    try:
        config = load_experiment_config(cfg_path, overrides)
        summary = train(
            config,
            out,
            resume=bool(args.resume),
            episodes=args.episodes,
            progress=not args.no_progress,
            final_eval=not args.no_final_eval,
        )
    except (ConfigError, CheckpointError, FileExistsError, NonFiniteLossError) as err:
        print(f"covermarl train: {type(err).__name__}: {err}")
        return 1
    brief = {k: v for k, v in summary.items() if k != "final_eval"}
    if summary["final_eval"] is not None:
        brief["final_coverage_pct"] = summary["final_eval"]["summary"]["coverage_pct"]["mean"]
    print(json.dumps(brief, indent=2, default=float))
    return 0
