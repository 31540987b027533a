"""Array-based sum tree (with a min tree beside it) for prioritized replay, vectorized in NumPy.

Why by hand: prioritized replay needs ``O(log N)`` priority updates and prefix-sum searches
for a whole batch at once. No well-kept library offers a vectorized NumPy sum tree without
pulling in a framework: TorchRL's ``SumSegmentTree`` needs ``torchrl`` + ``tensordict`` (and
its C++ extension), the OpenAI-baselines / Dopamine trees loop in Python per item, and
cpprb brings its own buffer. Sixty lines of NumPy that descend the tree level by level for the
whole batch do the job with no dependency.

Speed: docs/training.md ("Prioritized replay").

Layout: ``P = next power of two >= capacity`` leaves live at array positions ``[P, 2P)``; node
``n`` has children ``2n`` and ``2n + 1``; the root is node 1. Unused leaves hold 0 and can
never be found by ``find_prefix_sum``.
"""

from __future__ import annotations

import numpy as np

from covermarl.buffers.storage import as_index_array, check_positive_int

__all__ = ["SumTree"]


class SumTree:
    """Sum tree over ``capacity`` non-negative leaf values, with a min tree of positive leaves.

    All operations take whole batches: ``update`` writes ``(B,)`` leaves and recomputes their
    ancestors level by level; ``find_prefix_sum`` descends ``log2(P)`` levels for ``(B,)``
    queries at once. No per-item Python loop.

    A leaf of value 0 is an empty slot: it adds nothing to ``total``, is never returned by
    ``find_prefix_sum`` and is ignored by ``min``.
    """

    def __init__(self, capacity: int) -> None:
        self._capacity = check_positive_int(capacity, "capacity")
        self._leaves = 1 << (self._capacity - 1).bit_length()  # P, a power of two
        self._depth = self._leaves.bit_length() - 1  # levels below the root
        self._sum = np.zeros(2 * self._leaves, dtype=np.float64)
        self._min = np.full(2 * self._leaves, np.inf, dtype=np.float64)

    @property
    def capacity(self) -> int:
        """Number of usable leaves."""
        return self._capacity

    @property
    def total(self) -> float:
        """Sum of all leaf values."""
        return float(self._sum[1])

    @property
    def min(self) -> float:
        """Smallest positive leaf value (``inf`` when every leaf is 0)."""
        return float(self._min[1])

    def get(self, indices: object) -> np.ndarray:
        """Leaf values at ``indices`` ``(B,)`` -> ``(B,) float64``."""
        idx = self._check_indices(indices)
        return self._sum[idx + self._leaves]

    def leaves(self) -> np.ndarray:
        """A copy of all leaf values, ``(capacity,) float64``."""
        return self._sum[self._leaves : self._leaves + self._capacity].copy()

    def update(self, indices: object, values: object) -> None:
        """Set leaves ``indices`` ``(B,)`` to ``values`` ``(B,)`` and refresh their ancestors.

        Duplicate indices in one batch: the last write wins (as a Python loop would do).

        Raises:
            TypeError: non-integer indices.
            ValueError: indices out of range, mismatched shapes, or values that are negative,
                NaN or infinite.
        """
        idx = self._check_indices(indices)
        vals = np.asarray(values, dtype=np.float64)
        if vals.shape != idx.shape:
            raise ValueError(f"values shape {vals.shape} differs from indices shape {idx.shape}")
        _check_values(vals)
        if idx.size == 0:
            return
        # NumPy leaves the winner of duplicate fancy assignments unspecified: keep the last
        # occurrence explicitly (first occurrence in the reversed batch).
        uniq, first_in_reversed = np.unique(idx[::-1], return_index=True)
        nodes = uniq + self._leaves
        vals = vals[::-1][first_in_reversed]
        self._sum[nodes] = vals
        self._min[nodes] = np.where(vals > 0, vals, np.inf)
        for _ in range(self._depth):
            # Parents repeat where siblings were both updated; each copy writes the same value
            # (recomputed from the children, so no drift), so repeats are harmless.
            nodes >>= 1
            left = nodes << 1
            self._sum[nodes] = self._sum[left] + self._sum[left + 1]
            self._min[nodes] = np.minimum(self._min[left], self._min[left + 1])

    def set_all(self, values: object) -> None:
        """Replace every leaf with ``values`` ``(capacity,)`` and rebuild the tree in O(P)."""
        vals = np.asarray(values, dtype=np.float64)
        if vals.shape != (self._capacity,):
            raise ValueError(f"values must have shape ({self._capacity},), got {vals.shape}")
        _check_values(vals)
        p = self._leaves
        self._sum[p:] = 0.0
        self._sum[p : p + self._capacity] = vals
        self._min[p:] = np.where(self._sum[p:] > 0, self._sum[p:], np.inf)
        n = p // 2
        while n >= 1:  # one slice operation per level
            self._sum[n : 2 * n] = self._sum[2 * n : 4 * n : 2] + self._sum[2 * n + 1 : 4 * n : 2]
            self._min[n : 2 * n] = np.minimum(
                self._min[2 * n : 4 * n : 2], self._min[2 * n + 1 : 4 * n : 2]
            )
            n //= 2

    def find_prefix_sum(self, values: object) -> np.ndarray:
        """For each query ``v`` ``(B,)`` in ``[0, total]``, the leaf ``i`` with
        ``sum(leaves[:i]) <= v < sum(leaves[:i+1])`` -> ``(B,) int64``.

        The descent never enters an empty subtree, so a query at ``total`` (or rounding just
        past the last positive leaf) returns the last positive leaf, never an empty slot.

        Raises:
            ValueError: the tree is empty (total 0), or a query is NaN, negative or > total.
        """
        v = np.array(values, dtype=np.float64)  # a copy: the descent subtracts in place
        if v.ndim != 1:
            raise ValueError(f"values must be 1-D, got shape {v.shape}")
        total = self._sum[1]
        if total <= 0.0:
            raise ValueError("find_prefix_sum on an empty tree (total priority is 0)")
        if v.size and not (np.all(v >= 0.0) and np.all(v <= total)):  # NaN fails both
            raise ValueError(f"prefix-sum queries must lie in [0, total={total}]")
        nodes = np.ones(v.shape, dtype=np.int64)
        for _ in range(self._depth):
            left = nodes << 1
            left_sum = self._sum[left]
            go_right = (v >= left_sum) & (self._sum[left + 1] > 0.0)
            v -= left_sum * go_right
            nodes = left + go_right
        return nodes - self._leaves

    def _check_indices(self, indices: object) -> np.ndarray:
        """Validate leaf indices: 1-D integers in ``[0, capacity)``."""
        idx = as_index_array(indices, "indices")
        if idx.ndim != 1:
            raise ValueError(f"indices must be 1-D, got shape {idx.shape}")
        if idx.size and (idx.min() < 0 or idx.max() >= self._capacity):
            raise ValueError(f"indices must lie in [0, {self._capacity})")
        return idx


def _check_values(vals: np.ndarray) -> None:
    """Leaf values must be finite and non-negative."""
    if vals.size and not (np.all(np.isfinite(vals)) and np.all(vals >= 0.0)):
        raise ValueError("sum tree values must be finite and >= 0 (no NaN, inf or negatives)")
