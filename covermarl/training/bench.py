"""`covermarl bench train`: environment steps/s and updates/s of training, two variants.

For the given config, once with per-agent networks (`algo.share_parameters: false`, the
paper) and once with shared networks (`true`), in the same process:

* `env_steps_per_s`: transitions per second of collection (actor forward with Gumbel
  exploration, batched core step, replay write), `train.num_envs` envs at a time;
* `updates_per_s`: MADDPG updates per second (sample, gather, update, PER priorities);
* `est_train_s`: the wall time the config's schedule would take at these rates,
  `T / env_steps_per_s + U / updates_per_s` with `T = episodes * max_steps` transitions and
  `U` the schedule's update count (evaluation excluded).

JSON (`--json`): `{"config", "num_envs", "updates_per_step", "episodes", "variants":
{"per_agent": {...}, "shared": {...}}}`, each variant with the keys above.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from typing import Any

from covermarl.policy import random_allowed_actions
from covermarl.training.config import ExperimentConfig

__all__ = ["bench_train"]


def _bench_variant(config: ExperimentConfig, updates: int, steps: int) -> dict[str, float]:
    from covermarl.training.off_policy import Trainer

    with tempfile.TemporaryDirectory() as tmp:
        tr = Trainer(config, tmp, progress=False, tensorboard=False)
        e = config.train.num_envs
        need = max(config.replay.batch_size, config.replay.seq_len + config.replay.burn_in) * 2
        while len(tr.storage) < need * e or not tr.replay_ready:  # random warm-up fill
            tr.collector.step(random_allowed_actions(tr.collector.obs.mask, tr.rng))
        tr.env_steps = config.train.warmup_steps  # act with the actors from now on
        fn = tr.learner.intrinsic_fn()
        t0 = time.perf_counter()
        for _ in range(steps):
            tr.collect(fn)
        env_sps = steps * e / (time.perf_counter() - t0)
        tr.update_once()  # first call allocates
        t0 = time.perf_counter()
        for _ in range(updates):
            tr.update_once()
        ups = updates / (time.perf_counter() - t0)
        expected_updates = tr.expected_updates()
    total = config.train.episodes * config.env.max_steps
    return {
        "env_steps_per_s": env_sps,
        "updates_per_s": ups,
        "schedule_updates": float(expected_updates),
        "est_train_s": total / env_sps + expected_updates / ups,
    }


def bench_train(config: ExperimentConfig, updates: int = 200, steps: int = 200) -> dict[str, Any]:
    """Measure both parameter-sharing variants of `config` (see the module docstring)."""
    out: dict[str, Any] = {
        "num_envs": config.train.num_envs,
        "updates_per_step": config.train.updates_per_step,
        "episodes": config.train.episodes,
        "variants": {},
    }
    for name, shared in (("per_agent", False), ("shared", True)):
        cfg = config.replace(algo=dataclasses.replace(config.algo, share_parameters=shared))
        out["variants"][name] = _bench_variant(cfg, updates, steps)
    return out
