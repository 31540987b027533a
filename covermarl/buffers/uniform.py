"""Uniform transition sampler, the `SampleBatch` it returns, and the sampler protocol.

A sampler decides which ``(t, e)`` pairs of a `Storage` go into a batch; the learner then
calls ``storage.gather(batch.t_idx, batch.e_idx)`` and scales its per-item loss by
``batch.weights``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from covermarl.buffers.storage import Storage, check_positive_int, check_rng

__all__ = ["SampleBatch", "Sampler", "UniformSampler"]


class SampleBatch(NamedTuple):
    """Indices of one sampled batch of transitions and their importance-sampling weights.

    Fields:
        t_idx: ``(B,) int64`` storage rows.
        e_idx: ``(B,) int64`` env columns.
        weights: ``(B,) float32`` loss weights (all 1 for uniform sampling).
    """

    t_idx: np.ndarray
    e_idx: np.ndarray
    weights: np.ndarray


@runtime_checkable
class Sampler(Protocol):
    """What the learner needs from a transition sampler over a `Storage`."""

    def sample(self, batch_size: int, rng: np.random.Generator) -> SampleBatch:
        """Draw ``batch_size`` transitions."""
        ...

    def update_priorities(self, t_idx: object, e_idx: object, priorities: object) -> None:
        """Report ``|δ|`` ``(B,)`` for sampled items (no-op for uniform)."""
        ...

    def on_add(self) -> None:
        """Hook: call after each ``Storage.add``."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """Checkpointable sampler state."""
        ...

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore ``state_dict()``."""
        ...


class UniformSampler:
    """Uniform sampling with replacement over every stored transition.

    Each draw picks one of the ``len(storage)`` transitions with probability ``1/N``; weights
    are all 1. Stateless apart from the storage reference, so its state dict is trivial.
    """

    def __init__(self, storage: Storage) -> None:
        if not isinstance(storage, Storage):
            raise TypeError(f"storage must be a Storage, got {type(storage).__name__}")
        self.storage = storage

    def sample(self, batch_size: int, rng: np.random.Generator) -> SampleBatch:
        """Draw ``batch_size`` transitions uniformly (with replacement).

        Raises:
            ValueError: the storage is empty or ``batch_size < 1``.
            TypeError: ``rng`` is not a ``np.random.Generator``.
        """
        batch_size = check_positive_int(batch_size, "batch_size")
        check_rng(rng)
        n = len(self.storage)
        if n == 0:
            raise ValueError("cannot sample from an empty storage")
        # Filled rows are always [0, steps_filled), so flat indices t * E + e cover [0, n).
        flat = rng.integers(0, n, size=batch_size, dtype=np.int64)
        num_envs = self.storage.num_envs
        return SampleBatch(
            t_idx=flat // num_envs,
            e_idx=flat % num_envs,
            weights=np.ones(batch_size, dtype=np.float32),
        )

    def update_priorities(self, t_idx: object, e_idx: object, priorities: object) -> None:
        """No-op: uniform sampling has no priorities (kept for a common learner code path)."""

    def on_add(self) -> None:
        """No-op: new rows are sampled as soon as they are stored."""

    def state_dict(self) -> dict[str, Any]:
        """Trivial state (the kind only), for a uniform checkpoint layout."""
        return {"kind": "uniform"}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Check that ``state`` came from a uniform sampler.

        Raises:
            ValueError: the state is from another sampler kind.
        """
        if state.get("kind") != "uniform":
            raise ValueError(f"expected a uniform sampler state, got kind {state.get('kind')!r}")
