"""Short seeded learning tests (marked `learning`): trained agents beat `random` coverage.

Both run on a 5x5 open grid with 2 agents and 15-step episodes and compare the final
held-out evaluation of `best.pt` (100 episodes, greedy actions) with the random planner on
the same held-out seeds. Measured on the 2-core CPU: MADDPG ~ 90% after 1200 episodes in
~35 s, the full framework ~ 85-89% after 1000-1200 episodes in ~2-3 min; random ~ 51%.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import torch

from covermarl.evaluation.evaluate import evaluate_policy
from covermarl.planners import make_planner
from covermarl.training.config import ExperimentConfig
from covermarl.training.off_policy import train

torch.set_num_threads(1)
MARGIN = 15.0  # percentage points above random


def config(**sections: dict[str, Any]) -> ExperimentConfig:
    base: dict[str, Any] = {
        "env": {"height": 5, "width": 5, "n_static_obstacles": 0, "n_agents": 2,
                "n_dynamic_obstacles": 0, "max_steps": 15, "observation": "etr", "window": 3},
        "algo": {"share_parameters": True},
        "model": {"actor_hidden": [64, 64], "critic_hidden": [128, 128]},
        "replay": {"capacity": 20000, "batch_size": 64},
        "train": {"episodes": 1200, "num_envs": 8, "warmup_steps": 500, "updates_per_step": 1,
                  "eval_every": 200, "eval_episodes": 40, "checkpoint_every": 400, "seed": 0},
        "eval": {"episodes": 100},
    }  # fmt: skip
    for name, values in sections.items():
        base[name] = {**base.get(name, {}), **values}
    return ExperimentConfig.from_dict(base)


def _check_beats_random(cfg: ExperimentConfig, out: Path) -> None:
    summary = train(cfg, out, progress=False, tensorboard=False)
    learned = summary["final_eval"]["summary"]["coverage_pct"]["mean"]
    rand = evaluate_policy(make_planner("random", cfg.env, 0), cfg.env, cfg.eval.episodes,
                           seed=cfg.eval.seed)["summary"]["coverage_pct"]["mean"]  # fmt: skip
    assert learned > rand + MARGIN, f"learned {learned:.1f}% vs random {rand:.1f}%"


@pytest.mark.learning
@pytest.mark.timeout(600)
def test_maddpg_beats_random_on_a_tiny_grid(tmp_path: Path) -> None:
    _check_beats_random(config(), tmp_path / "maddpg")


@pytest.mark.learning
@pytest.mark.timeout(900)
def test_full_framework_beats_random_on_a_tiny_grid(tmp_path: Path) -> None:
    cfg = config(
        model={"actor": "cnn_lstm", "critic": "cnn"},
        replay={"prioritized": True, "seq_len": 4, "burn_in": 2},
        curiosity={"enabled": True, "alpha_curiosity": 0.1},
        train={"episodes": 1000},
    )
    _check_beats_random(cfg, tmp_path / "full")
