"""`covermarl bench replay`: sum-tree sample/update microseconds."""

from __future__ import annotations

import argparse
import json
import platform

from covermarl.buffers.bench import _cpu_count, bench_replay
from covermarl.checks import positive_int

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `covermarl bench replay`."""
    parser.add_argument("--capacity", type=positive_int, default=100_000, help="items stored")
    parser.add_argument("--batch-size", type=positive_int, default=128)
    parser.add_argument("--repeats", type=positive_int, default=200, help="timed calls (median)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    """`covermarl bench replay`: print PER sample/update microseconds per batch."""
    result: dict[str, object] = dict(bench_replay(args.capacity, args.batch_size, args.repeats))
    result["machine"] = f"{platform.processor() or platform.machine()}, {_cpu_count()} cores"
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:>18}: {value}")
    return 0
