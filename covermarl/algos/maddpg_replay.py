"""MADDPG's replay side: which sampler, when learning starts, batches and PER priorities.

`MADDPGReplay` is a mixin of `MADDPG` (`covermarl.algos.maddpg`), not a component: the
off-policy loop (`covermarl.training.off_policy`) calls these methods on the learner, and they
read the learner's replay config and last TD errors (declared below). They live apart from
the update because they are the storage-facing half: turning stored transitions or R2D2
windows into a time-first `Batch` of tensors, and |TD| back into window priorities, while
`maddpg.py` keeps the update reading like its equations.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from covermarl.algos.base import Priorities
from covermarl.buffers import (
    PrioritizedSampler,
    SequenceSampler,
    Storage,
    UniformSampler,
    combine_td_errors,
)
from covermarl.buffers.config import ReplayConfig


@dataclass
class Batch:
    """A replayed batch as tensors, time first: ``T`` steps of ``B`` windows (T = 1 for
    feed-forward actors). Only the last ``T - burn_in`` steps carry loss.

    grid, next_grid (T,B,k,C,z,z) uint8; vector, next_vector (T,B,k,V+M) float32
    (`learner_vector`: M = 2 G G floats of the coverage map, 0 when off);
    mask, next_mask (T,B,k,A) bool; state_grid, next_state_grid (T,B,5,H,W) uint8;
    state_vector, next_state_vector (T,B,S) float32; action (T,B,k) int64;
    reward (T,B,k) float32; terminated (T,B,k) bool (agent terminated after the step);
    first (T,B) bool (o_t starts an episode); weights (B,) float32 IS weights.
    """

    grid: torch.Tensor
    vector: torch.Tensor
    mask: torch.Tensor
    state_grid: torch.Tensor
    state_vector: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    terminated: torch.Tensor
    next_grid: torch.Tensor
    next_vector: torch.Tensor
    next_mask: torch.Tensor
    next_state_grid: torch.Tensor
    next_state_vector: torch.Tensor
    first: torch.Tensor
    weights: torch.Tensor
    burn_in: int = 0
    sample: Any = None
    """The sampler's `SampleBatch` / `SequenceBatch` (indices, for the new priorities)."""


_BATCH_KEYS = tuple(
    k for k in Batch.__dataclass_fields__ if k not in ("weights", "burn_in", "sample")
)
"""Batch fields read from storage (the transition schema's keys)."""


class MADDPGReplay:
    """`MADDPG`'s replay-side methods (see the module docstring)."""

    replay: ReplayConfig
    recurrent: bool
    warmup_steps: int
    device: torch.device
    _last_td: np.ndarray | None  # (T', B) |TD| of the last update, mean over agents
    mark_stage: Callable[[str], None]

    def make_sampler(self, storage: Storage, beta_steps: int) -> Any:
        """Sequence windows for recurrent actors, else PER or uniform transitions."""
        rc = self.replay
        if self.recurrent:
            return SequenceSampler(
                storage,
                rc.seq_len,
                rc.burn_in,
                rc.prioritized,
                alpha=rc.alpha,
                beta_start=rc.beta_start,
                beta_steps=beta_steps,
                eps=rc.eps,
            )
        if rc.prioritized:
            return PrioritizedSampler(storage, rc.alpha, rc.beta_start, beta_steps, rc.eps)
        return UniformSampler(storage)

    @property
    def batch_items(self) -> int:
        """Items drawn per update: `batch_size` transitions, or for recurrent actors
        `ceil(batch_size / seq_len)` windows, so one update trains on about `batch_size`
        loss-carrying steps either way (see docs/training.md)."""
        rc = self.replay
        return -(-rc.batch_size // rc.seq_len) if self.recurrent else rc.batch_size

    def replay_ready(self, storage: Storage, sampler: Any) -> bool:
        """Enough stored transitions to learn (after a resume without replay: refilled)."""
        need = max(self.replay.batch_size, min(self.warmup_steps, storage.capacity))
        if len(storage) < need:
            return False
        return not (self.recurrent and sampler.num_valid_starts == 0)

    def sample(self, sampler: Any, rng: np.random.Generator) -> Batch:
        """Draw `batch_items` from `sampler` and turn them into tensors (time first)."""
        sb = sampler.sample(self.batch_items, rng)
        self.mark_stage("sample")
        data = sampler.storage.gather(sb.t_idx, sb.e_idx)
        self.mark_stage("gather")
        seq = self.recurrent

        def t(x: np.ndarray) -> torch.Tensor:
            a = torch.from_numpy(x)
            a = a.transpose(0, 1) if seq else a.unsqueeze(0)  # (T, B, ...)
            return self._to_device(a)

        burn = sampler.burn_in if seq else 0
        if seq:
            assert not sb.loss_mask[:, :burn].any() and sb.loss_mask[:, burn:].all()
        fields = {k: t(data[k]) for k in _BATCH_KEYS}
        fields["action"] = fields["action"].to(torch.int64)
        batch = Batch(
            **fields, weights=self._to_device(torch.from_numpy(sb.weights)), burn_in=burn,
            sample=sb,
        )  # fmt: skip
        self.mark_stage("to_device")
        return batch

    def _to_device(self, x: torch.Tensor) -> torch.Tensor:
        """CPU: as is. CUDA: a page-locked staging copy, then an asynchronous copy (the
        update queues behind it without a host wait)."""
        if self.device.type == "cuda":
            x = x.contiguous().pin_memory()
        return x.to(self.device, non_blocking=True)  # a no-op on CPU

    def priorities(self, batch: Batch) -> Priorities | None:
        """PER priorities from the last update's |TD|: per transition the mean over agents,
        per window eta max + (1 - eta) mean over its steps (R2D2). None without PER."""
        if not self.replay.prioritized or self._last_td is None:
            return None
        td = self._last_td  # (T', B)
        prio = combine_td_errors(td.T, eta=self.replay.eta) if self.recurrent else td[0]
        return batch.sample.t_idx, batch.sample.e_idx, prio
