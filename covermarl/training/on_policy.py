"""The on-policy training loop (MAPPO / IPPO) on the batched core, and its command line.

    rollout: T steps of E auto-resetting envs -> `RolloutBuffer` (one batched actor forward
             and one `CoverageCore.step` per step; truncated episodes get V(final_obs))
    update:  `PPOLearner.update(rollout)` (GAE, minibatch epochs)
    every `train.eval_every` updates: greedy coverage on `train.eval_episodes` held-out maps of
             the odd stream `train.eval_seed` (never the final evaluation's stream)
    end:     greedy and sampled evaluation on `eval.episodes` maps of `eval.seed`, written to
             `<out>/summary.json` (+ `updates.csv`, `eval.csv`, `last.pt`).

Run: ``python -m covermarl.training.on_policy --config configs/paper/mappo_etr_10x10_w9.yaml
--out runs/mappo_w9 [--set algo.total_env_steps=...] [--summary results/ppo/x.json]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from covermarl.algos.ppo import PPOConfig, PPOLearner, make_ppo
from covermarl.buffers.rollout import RolloutBuffer
from covermarl.config_io import ConfigError, apply_overrides, from_dict, load_yaml, to_dict
from covermarl.env.config import EnvConfig
from covermarl.env.core import CoverageCore
from covermarl.evaluation.evaluate import evaluate_policy
from covermarl.evaluation.seeds import train_seeds
from covermarl.io import write_json_atomic
from covermarl.training.checkpoint import write_checkpoint

__all__ = ["OnPolicyRunConfig", "OnPolicyTrainConfig", "collect", "load_run_config", "train"]


@dataclass(frozen=True)
class OnPolicyTrainConfig:
    """Schedule and resources of an on-policy run."""

    seed: int = 0
    """Base seed: network init, sampling and the training env seeds (`train_seeds`)."""
    torch_threads: int = 2
    """torch.set_num_threads (0 = torch's default); see docs/ppo.md for the measurement."""
    max_minutes: float | None = None
    """Wall-clock budget in minutes (None = none)."""
    max_cpu_minutes: float | None = None
    """Budget of this process's CPU time in minutes (None = none): on a machine shared with
    other jobs it measures the work a run gets, as wall time would on an idle machine.

    With a budget the lr and entropy schedules follow whichever of env steps, wall time and
    CPU time is used up fastest, and the run stops at the first rollout boundary where one is
    spent; a run whose budget binds is then no longer a function of the seed alone."""
    eval_every: int = 10
    """Greedy progress evaluation every this many updates (0 = never)."""
    eval_episodes: int = 50
    """Maps of each progress evaluation."""
    eval_seed: int = 7
    """Base seed of the progress evaluations' odd stream (differs from `eval.seed`)."""

    def __post_init__(self) -> None:
        if self.seed < 0:
            raise ConfigError(f"train.seed must be >= 0, got {self.seed}")
        if self.torch_threads < 0:
            raise ConfigError(f"train.torch_threads must be >= 0, got {self.torch_threads}")
        for name in ("max_minutes", "max_cpu_minutes"):
            value = getattr(self, name)
            if value is not None and value <= 0:
                raise ConfigError(f"train.{name} must be > 0 or null, got {value}")
        if self.eval_every < 0 or self.eval_episodes < 1:
            raise ConfigError("train.eval_every must be >= 0 and train.eval_episodes >= 1")


@dataclass(frozen=True)
class OnPolicyEvalConfig:
    """The final held-out evaluation (greedy and sampled)."""

    episodes: int = 100
    """Maps of the final evaluation."""
    seed: int = 1
    """Base seed of its odd stream (`eval_seeds`)."""

    def __post_init__(self) -> None:
        if self.episodes < 1 or self.seed < 0:
            raise ConfigError("eval.episodes must be >= 1 and eval.seed >= 0")


@dataclass(frozen=True)
class OnPolicyRunConfig:
    """A full on-policy run: environment, learner, schedule, evaluation."""

    env: EnvConfig = field(default_factory=EnvConfig)
    """The coverage environment."""
    algo: PPOConfig = field(default_factory=PPOConfig)
    """The PPO learner (`name: mappo | ippo`)."""
    train: OnPolicyTrainConfig = field(default_factory=OnPolicyTrainConfig)
    """Schedule and resources."""
    eval: OnPolicyEvalConfig = field(default_factory=OnPolicyEvalConfig)
    """Final held-out evaluation."""


def load_run_config(path: str | Path | None, overrides: Sequence[str] = ()) -> OnPolicyRunConfig:
    """Read a YAML run config and apply ``key.sub=value`` overrides (unknown keys raise)."""
    data = {} if path is None else load_yaml(path)
    return from_dict(OnPolicyRunConfig, apply_overrides(data, list(overrides)), where="config")


# ------------------------------------------------------------------ collection
@dataclass
class Collector:
    """The env batch and the actor state carried between rollouts."""

    core: CoverageCore
    obs: Any
    hidden: Any
    episode_coverage: list[float] = field(default_factory=list)
    episode_return: list[float] = field(default_factory=list)
    running_return: np.ndarray | None = None


def make_collector(learner: PPOLearner, env: EnvConfig, num_envs: int, seed: int) -> Collector:
    """E auto-resetting envs seeded from the training stream of `seed`."""
    core = CoverageCore(env, num_envs, autoreset=True)
    obs = core.reset(train_seeds(seed, num_envs))
    return Collector(core, obs, learner.initial_hidden(num_envs), running_return=np.zeros(num_envs))


@torch.no_grad()
def collect(learner: PPOLearner, col: Collector, buf: RolloutBuffer) -> None:
    """Fill `buf` with `buf.length` steps of every env (no loop over envs or agents)."""
    buf.clear()
    assert col.running_return is not None
    for _ in range(buf.length):
        h_in = None if col.hidden is None else col.hidden.numpy()
        actions, col.hidden, extras = learner.act(col.obs, col.hidden, explore=True)
        buf.add_step(col.obs, actions, extras["logp"], extras["value"], h_in)
        res = col.core.step(actions)
        boot = None
        if res.done_idx.size and res.truncated.any():
            boot = learner.values(res.final_obs)
        buf.add_result(res, boot)
        col.running_return += res.reward.sum(-1)
        if res.done_idx.size:
            col.episode_coverage.extend(res.coverage[res.done_idx].tolist())
            col.episode_return.extend(col.running_return[res.done_idx].tolist())
            col.running_return[res.done_idx] = 0.0
        col.obs = res.obs
    buf.finish(col.obs, learner.values(col.obs))


def make_buffer(learner: PPOLearner, c: PPOConfig) -> RolloutBuffer:
    """A rollout buffer sized for `learner` and `c`."""
    return RolloutBuffer(
        c.rollout_length,
        c.num_envs,
        learner.k,
        learner.grid_shape,
        learner.vector_dim,
        learner.state_shape,
        learner.state_dim,
        hidden_size=c.hidden if c.recurrent else 0,
        keep_final_obs=c.curiosity,
    )


def _coverage(report: dict[str, Any]) -> dict[str, Any]:
    s = report["summary"]
    return {key: s[key] for key in ("coverage_pct", "steps_to_95", "steps_to_100", "return")}


# ------------------------------------------------------------------ the loop
def train(
    cfg: OnPolicyRunConfig, out_dir: str | Path, progress: bool = True, save: bool = True
) -> dict[str, Any]:
    """Train, evaluate and write the run folder; returns the summary dict."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if cfg.train.torch_threads:
        torch.set_num_threads(cfg.train.torch_threads)
    c = cfg.algo
    learner = make_ppo(c, cfg.env, seed=cfg.train.seed)
    col = make_collector(learner, cfg.env, c.num_envs, cfg.train.seed)
    buf = make_buffer(learner, c)
    load0 = os.getloadavg()
    t0, cpu0 = time.perf_counter(), time.process_time()

    def progress_now(updates_done: int) -> float:
        frac = updates_done / c.updates
        if cfg.train.max_minutes is not None:
            frac = max(frac, (time.perf_counter() - t0) / (60 * cfg.train.max_minutes))
        if cfg.train.max_cpu_minutes is not None:
            frac = max(frac, (time.process_time() - cpu0) / (60 * cfg.train.max_cpu_minutes))
        return frac

    t_collect = t_update = t_eval = 0.0
    curve: list[dict[str, float]] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=c.updates, unit="upd", desc=f"{c.name}", file=sys.stderr)
    stopped_early = False
    rows: list[dict[str, float]] = []
    timed = cfg.train.max_minutes is not None or cfg.train.max_cpu_minutes is not None
    for u in range(c.updates):
        ta = time.perf_counter()
        collect(learner, col, buf)
        tb = time.perf_counter()
        metrics = learner.update(buf, progress_now(u) if timed else None)
        tc = time.perf_counter()
        t_collect += tb - ta
        t_update += tc - tb
        n_ep = len(col.episode_coverage)
        cov = float(np.mean(col.episode_coverage[-200:])) * 100 if n_ep else float("nan")
        row = {
            "update": u + 1,
            "env_steps": learner.env_steps,
            "seconds": tc - t0,
            "cpu_seconds": time.process_time() - cpu0,
            "episodes": n_ep,
            "train_coverage_pct": cov,
            **metrics,
        }
        rows.append(row)
        _append_csv(out / "updates.csv", row)
        if cfg.train.eval_every and ((u + 1) % cfg.train.eval_every == 0 or u + 1 == c.updates):
            te = time.perf_counter()
            rep = evaluate_policy(
                learner.policy(greedy=True),
                cfg.env,
                cfg.train.eval_episodes,
                seed=cfg.train.eval_seed,
            )
            t_eval += time.perf_counter() - te
            g = rep["summary"]["coverage_pct"]["mean"]
            point = {
                "update": u + 1,
                "env_steps": learner.env_steps,
                "seconds": time.perf_counter() - t0,
                "greedy_coverage_pct": g,
            }
            curve.append(point)
            _append_csv(out / "eval.csv", point)
        if bar is not None:
            bar.set_postfix(
                cov=f"{cov:.1f}",
                greedy=f"{curve[-1]['greedy_coverage_pct']:.1f}" if curve else "-",
                ent=f"{metrics['entropy']:.2f}",
            )
            bar.update(1)
        if timed and progress_now(u + 1) >= 1.0:
            stopped_early = u + 1 < c.updates
            break
    if bar is not None:
        bar.close()
    train_s = time.perf_counter() - t0
    train_cpu_s = time.process_time() - cpu0
    load1 = os.getloadavg()
    if save:
        write_checkpoint(
            out / "last.pt", {"learner": learner.state_dict(), "run_config": to_dict(cfg)}
        )
    te = time.perf_counter()
    greedy = evaluate_policy(
        learner.policy(greedy=True), cfg.env, cfg.eval.episodes, seed=cfg.eval.seed
    )
    sampled = evaluate_policy(
        learner.policy(greedy=False, seed=cfg.eval.seed),
        cfg.env,
        cfg.eval.episodes,
        seed=cfg.eval.seed,
    )
    final_eval_s = time.perf_counter() - te
    summary = {
        "algo": c.name,
        "config": to_dict(cfg),
        "seed": cfg.train.seed,
        "greedy": _coverage(greedy),
        "sampled": _coverage(sampled),
        "eval": {"episodes": cfg.eval.episodes, "seed": cfg.eval.seed},
        "train_seconds": train_s,
        "train_cpu_seconds": train_cpu_s,
        "collect_seconds": t_collect,
        "update_seconds": t_update,
        "progress_eval_seconds": t_eval,
        "final_eval_seconds": final_eval_s,
        "env_steps": learner.env_steps,
        "updates": learner.updates_done,
        "stopped_early": stopped_early,
        "env_steps_per_s": learner.env_steps / train_s,
        "env_steps_per_cpu_s": learner.env_steps / train_cpu_s,
        "collect_env_steps_per_s": learner.env_steps / max(t_collect, 1e-9),
        "train_episodes": len(col.episode_coverage),
        "final_train_coverage_pct": rows[-1]["train_coverage_pct"] if rows else None,
        "progress_curve": curve,
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "loadavg_start": load0,
            "loadavg_end": load1,
            "torch_threads": torch.get_num_threads(),
        },
    }
    write_json_atomic(out / "summary.json", summary)
    return summary


def _append_csv(path: Path, row: dict[str, float]) -> None:
    new = not path.is_file()
    with path.open("a") as f:
        if new:
            f.write(",".join(row) + "\n")
        f.write(",".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in row.values()))
        f.write("\n")


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: train one run (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", required=True)
    p.add_argument("--out", required=True, help="run folder (e.g. runs/mappo_w9)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--summary", help="also copy the summary JSON here (e.g. results/ppo/...)")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    cfg = load_run_config(args.config, args.set)
    summary = train(cfg, args.out, progress=not args.no_progress)
    summary["command"] = " ".join(["python -m covermarl.training.on_policy", *sys.argv[1:]])
    summary["config_file"] = args.config
    if args.summary:
        write_json_atomic(args.summary, summary)
    g, s = summary["greedy"]["coverage_pct"], summary["sampled"]["coverage_pct"]
    print(
        f"greedy {g['mean']:.2f} {g['ci95']} sampled {s['mean']:.2f} {s['ci95']} "
        f"in {summary['train_seconds']:.0f} s ({summary['train_cpu_seconds']:.0f} CPU s), "
        f"{summary['env_steps_per_s']:.0f} env steps/s"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
