"""DARP with and without the iterated joint search (`DarpPlanner(team_kicks=K)`) on the maps
of `covermarl bench planners`, same episodes, one table.

    python benchmarks/darp_kicks.py --maps rooms,blocks --kicks 0,40 --episodes 50

`covermarl bench planners --planner-option darp.team_kicks=K` runs one K per command; this
script passes each `--kicks` value to `DarpPlanner` (`bench_map(..., options=)`) and puts them
in one table, with the bench's episodes and row figures.
"""

from __future__ import annotations

import argparse

from covermarl.cli.bench_planners import bench_map


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", default="rooms,blocks")
    parser.add_argument("--kicks", default="0,40")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print("| map | team_kicks | steps to 100% | makespan / bound | censored | CPU s / episode |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name in args.maps.split(","):
        for kicks in (int(k) for k in args.kicks.split(",")):
            options = {"team_kicks": kicks}
            (row,) = bench_map(name, ["darp"], args.episodes, args.seed, options=options)
            steps, ratio = row["steps_to_100"], row["makespan_ratio"]
            print(
                f"| {name} | {kicks} | {steps:.1f} | {ratio:.3f} | {row['censored']} "
                f"| {row['cpu_seconds_per_episode']:.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
