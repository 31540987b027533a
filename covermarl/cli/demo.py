"""`covermarl demo`: the README's main job on its defaults.

1. train `configs/default.yaml` (about 2-3 minutes on a 2-core CPU; `--episodes` to change);
2. evaluate the best checkpoint against the `random` and `greedy` planners on the same
   held-out maps (odd seed stream, never seen in training);
3. write pictures to `--out` (default `runs/demo`): `curves.png` (reward and coverage over
   training), `coverage_curves.png` (coverage vs step, all policies), `heatmap.png` (mean
   visits per cell of the learned policy), `episode.gif` (one held-out episode);
4. print a summary table and write `demo_summary.json`.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from covermarl.checks import input_file, output_dir, positive_int
from covermarl.config_io import configs_dir
from covermarl.io import write_json_atomic

__all__ = ["add_arguments", "demo", "run"]


def demo(
    config_path: str | Path | None = None,
    out: str | Path = "runs/demo",
    episodes: int | None = None,
    eval_episodes: int | None = None,
    overrides: tuple[str, ...] = (),
    progress: bool = True,
) -> dict[str, Any]:
    """Train, evaluate against random and greedy, draw pictures; returns the summary dict
    (`run_dir`, `coverage_pct` per policy, `pictures`, `train_wall_s`).

    A folder that already holds a finished demo run is trained further only if `episodes`
    exceeds what it has; otherwise it is evaluated again (so the command is re-runnable).
    """
    from covermarl.evaluation.evaluate import evaluate_policy
    from covermarl.planners import make_planner
    from covermarl.training.checkpoint import load_policy, read_checkpoint
    from covermarl.training.config import load_experiment_config
    from covermarl.training.off_policy import plot_training_curves, train
    from covermarl.viz.plots import coverage_curves, curve_arrays, visitation_heatmap
    from covermarl.viz.render import render_episode_gif

    path = Path(config_path) if config_path is not None else configs_dir() / "default.yaml"
    config = load_experiment_config(path, list(overrides))
    out = Path(out)
    resume = (out / "last.pt").exists()
    if resume:
        done = read_checkpoint(out / "last.pt")["trainer"]["episodes_done"]
        episodes = max(done, episodes or config.train.episodes)
    summary = train(config, out, resume=resume, episodes=episodes, progress=progress,
                    final_eval=False)  # fmt: skip
    n_eval = eval_episodes or config.eval.episodes
    learned, _ = load_policy(out)
    policies: dict[str, Any] = {"learned (MADDPG)": learned}
    for name in ("random", "greedy"):
        policies[name] = make_planner(name, config.env, config.eval.seed)
    reports: dict[str, Any] = {}
    for name, policy in policies.items():
        reports[name] = evaluate_policy(
            policy, config.env, n_eval, seed=config.eval.seed, policy_name=name,
            record_visits=name.startswith("learned"),
        )  # fmt: skip
    pictures = {"curves": plot_training_curves(out)}
    pictures["coverage_curves"] = coverage_curves(
        {n: curve_arrays(r["summary"]["coverage_curve"]) for n, r in reports.items()},
        out / "coverage_curves.png",
        title=f"held-out coverage ({n_eval} maps)",
    )
    vis = reports["learned (MADDPG)"]["visits"]
    import numpy as np

    pictures["heatmap"] = visitation_heatmap(
        np.asarray(vis["mean"]), np.asarray(vis["static_fraction"]), out / "heatmap.png",
        title="learned policy: mean visits per cell",
    )  # fmt: skip
    from covermarl.evaluation.seeds import eval_seeds

    learned.reset()
    pictures["gif"] = render_episode_gif(
        learned, config.env, eval_seeds(config.eval.seed, 1)[0], out / "episode.gif"
    )
    result = {
        "run_dir": str(out),
        "episodes": summary["episodes"],
        "train_wall_s": summary["wall_s"],
        "eval_episodes": n_eval,
        "coverage_pct": {
            n: {
                "mean": r["summary"]["coverage_pct"]["mean"],
                "ci95": r["summary"]["coverage_pct"]["ci95"],
            }
            for n, r in reports.items()
        },
        "pictures": {k: str(v) for k, v in pictures.items() if v is not None},
    }
    # NaN kept as in earlier summaries (a censored makespan mean)
    write_json_atomic(
        out / "demo_summary.json", result, default=float, allow_nan=True, newline=False
    )
    return result


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """`covermarl demo` options."""
    parser.add_argument("--config", help="experiment YAML (default configs/default.yaml)")
    parser.add_argument("--out", default="runs/demo", help="output folder (default runs/demo)")
    parser.add_argument(
        "--episodes", type=positive_int, help="training episodes (default: the config's)"
    )
    parser.add_argument("--eval-episodes", type=positive_int, help="held-out episodes per policy")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Entry point of `covermarl demo`."""
    output_dir(args.out, "--out")
    if args.config:
        input_file(args.config, "--config")
    res = demo(args.config, args.out, args.episodes, args.eval_episodes,
               tuple(args.overrides), progress=not args.no_progress)  # fmt: skip
    print(f"\ncovermarl demo: {res['episodes']} training episodes in {res['train_wall_s']:.0f} s")
    print(f"held-out coverage over {res['eval_episodes']} maps (mean, 95% CI):")
    for name, c in res["coverage_pct"].items():
        lo, hi = c["ci95"]
        ci = "" if lo is None else f"  [{lo:.1f}, {hi:.1f}]"
        print(f"  {name:<18} {c['mean']:6.1f}%{ci}")
    print("pictures: " + ", ".join(res["pictures"].values()))
    return 0
