"""`covermarl bench train`: env steps/s and updates/s of training (see
`covermarl.training.bench`), optionally per update stage and against the naive reference."""

from __future__ import annotations

import argparse
import json

from covermarl.checks import input_file, positive_int
from covermarl.training.bench import bench_train
from covermarl.training.config import load_experiment_config

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """`covermarl bench train` options."""
    parser.add_argument("--config", required=True, help="experiment YAML")
    parser.add_argument("--updates", type=positive_int, default=200, help="updates to time")
    parser.add_argument("--steps", type=positive_int, default=200, help="batched env steps to time")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument(
        "--variants", default="per_agent,shared", help="comma-separated: per_agent, shared"
    )
    parser.add_argument("--stages", action="store_true", help="time each stage of an update")
    parser.add_argument(
        "--naive", metavar="PATH", help="also time the naive reference script (same run)"
    )
    parser.add_argument("--device", choices=("cpu", "cuda"), help="override train.device")
    parser.add_argument("--json", action="store_true", help="print JSON only")


def run(args: argparse.Namespace) -> int:
    """Entry point of `covermarl bench train`."""
    input_file(args.config, "--config")
    overrides = list(args.overrides)
    if args.device:
        overrides.append(f"train.device={args.device}")
    config = load_experiment_config(args.config, overrides)
    if config.train.torch_threads:
        import torch

        torch.set_num_threads(config.train.torch_threads)
    variants = tuple(v.strip() for v in args.variants.split(",") if v.strip())
    res = bench_train(config, args.updates, args.steps, variants, args.stages, args.naive)
    res["config"] = str(args.config)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print(
        f"{args.config}: E={res['num_envs']}, updates/step={res['updates_per_step']}, "
        f"threads={res['torch_threads']}, precision={res['precision']}"
    )
    for name, v in res["variants"].items():
        print(
            f"  {name:<9} env steps/s {v['env_steps_per_s']:8.0f}   updates/s "
            f"{v['updates_per_s']:7.2f} ({1e3 * v['update_s']:.0f} ms)   est. "
            f"{res['episodes']} episodes: {v['est_train_s'] / 60:.1f} min"
        )
        if "naive_ratio" in v:
            print(
                f"            naive per-agent reference {1e3 * v['naive_s']:.0f} ms/update: "
                f"{v['naive_ratio']:.2f}x faster"
            )
        for stage, ms in v.get("stages_ms", {}).items():
            print(f"            {stage:<24} {ms:8.1f} ms")
    return 0
