"""`covermarl bench train`: env steps/s and updates/s of training."""

from __future__ import annotations

import argparse
import json

from covermarl.training.bench import bench_train
from covermarl.training.config import load_experiment_config

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """`covermarl bench train` options."""
    parser.add_argument("--config", required=True, help="experiment YAML")
    parser.add_argument("--updates", type=int, default=200, help="updates to time")
    parser.add_argument("--steps", type=int, default=200, help="batched env steps to time")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--json", action="store_true", help="print JSON only")


def run(args: argparse.Namespace) -> int:
    """Entry point of `covermarl bench train`."""
    config = load_experiment_config(args.config, args.overrides)
    if config.train.torch_threads:
        import torch

        torch.set_num_threads(config.train.torch_threads)
    res = bench_train(config, updates=args.updates, steps=args.steps)
    res["config"] = str(args.config)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"{args.config}: E={res['num_envs']}, updates/step={res['updates_per_step']}")
    for name, v in res["variants"].items():
        print(
            f"  {name:<9} env steps/s {v['env_steps_per_s']:8.0f}   updates/s "
            f"{v['updates_per_s']:7.1f}   est. {res['episodes']} episodes: "
            f"{v['est_train_s'] / 60:.1f} min"
        )
    return 0
