"""Shared tiny experiment configs for the training tests."""

from __future__ import annotations

from typing import Any

from covermarl.training.config import ExperimentConfig


def tiny_config(**sections: dict[str, Any]) -> ExperimentConfig:
    """A seconds-fast config: 4x4 open grid, 2 agents, 8-step episodes, tiny MLPs; each
    keyword updates one section."""
    base: dict[str, Any] = {
        "env": {"height": 4, "width": 4, "n_static_obstacles": 0, "n_agents": 2,
                "n_dynamic_obstacles": 0, "max_steps": 8, "observation": "pil", "window": 3},
        "model": {"actor_hidden": [16], "critic_hidden": [16]},
        "replay": {"capacity": 2000, "batch_size": 16},
        "train": {"episodes": 8, "num_envs": 2, "warmup_steps": 20, "updates_per_step": 1,
                  "eval_every": 4, "eval_episodes": 2, "checkpoint_every": 4, "log_every": 5},
        "eval": {"episodes": 3},
    }  # fmt: skip
    for name, values in sections.items():
        base[name] = {**base.get(name, {}), **values}
    return ExperimentConfig.from_dict(base)
