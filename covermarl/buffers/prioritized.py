"""Prioritized experience replay (Schaul et al. 2016, paper section 4.4) over a `Storage`.

Formulas, with ``δ_i`` the TD error of item ``i`` and ``N`` the number of stored items:

    p_i  = (|δ_i| + eps) ** alpha                 priority (eps > 0 keeps it positive)
    P(i) = p_i / sum_j p_j                        sampling probability
    w_i  = (N P(i)) ** -beta / max_j (N P(j)) ** -beta  =  (p_i / p_min) ** -beta

The weight normaliser is the **global** maximum weight over all stored items, i.e. the one of
the minimum priority ``p_min`` (kept in a min tree beside the sum tree), as in OpenAI
baselines — not the maximum over the sampled batch of Schaul et al.'s Algorithm 1. A
transition's weight then depends only on its own priority, not on what else was drawn, and
all weights lie in ``(0, 1]``.

Conventions:
    * ``update_priorities`` takes the raw magnitudes ``|δ|`` (non-negative, finite) and applies
      ``(|δ| + eps) ** alpha`` itself. ``|δ| = 0`` is fine (eps keeps the priority positive);
      negative, NaN or infinite values raise ValueError. With ``eps > 0`` (checked at
      construction) and ``alpha <= 1`` every priority is ``>= min(eps, 1) > 0``.
    * MADDPG has k critics, so one transition has k TD errors: the learner passes the mean
      ``|δ|`` over agents. For sequences, `combine_td_errors` then reduces the time axis.
    * New items get the current maximum priority (initially 1), so each is seen at least
      once soon; a row that the ring overwrites gets the maximum priority too (its old
      priority belonged to the old item).
    * ``beta`` anneals linearly from ``beta_start`` to 1 over ``beta_steps`` calls of
      ``sample`` (one per learner update); the batch is drawn with the current beta and the
      count then advances.
    * Sampling is stratified by default (one draw in each of B equal slices of the total
      priority, as in Schaul et al.), which lowers the batch-to-batch variance; each draw's
      marginal probability is still ``P(i)``. ``stratified=False`` draws i.i.d.
    * A priority update that lands after the ring overwrote its row applies the old item's
      priority to the new one (as in every ring-buffer PER); it only shifts sampling odds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from covermarl.buffers.storage import Storage, as_index_array, check_positive_int, check_rng
from covermarl.buffers.sum_tree import SumTree
from covermarl.buffers.uniform import SampleBatch

__all__ = ["PrioritizedSampler", "PriorityCore", "combine_td_errors"]


def combine_td_errors(errors: object, eta: float = 0.9, mask: object = None) -> np.ndarray:
    """R2D2's sequence priority: ``eta * max_t |δ_t| + (1 - eta) * mean_t |δ_t|``.

    Args:
        errors: ``(B, T)`` TD errors of B windows over T time steps (signed or magnitudes;
            the absolute value is taken). With k critics, average ``|δ|`` over agents first.
        eta: mixing weight in ``[0, 1]`` (R2D2 uses 0.9).
        mask: optional ``(B, T)`` bool, True where a step counts (e.g. ``loss_mask``, which
            drops burn-in steps); each row needs at least one True.

    Returns:
        ``(B,) float64`` priorities-to-be (``|δ|`` scale), for ``update_priorities``.

    Raises:
        ValueError: wrong shapes, eta outside [0, 1], non-finite errors, or an all-False row.
    """
    if not (isinstance(eta, int | float) and 0.0 <= eta <= 1.0):
        raise ValueError(f"eta must be a number in [0, 1], got {eta!r}")
    err = np.abs(np.asarray(errors, dtype=np.float64))
    if err.ndim != 2:
        raise ValueError(f"errors must have shape (B, T), got {err.shape}")
    if not np.all(np.isfinite(err)):
        raise ValueError("errors must be finite (no NaN or inf)")
    if mask is None:
        return eta * err.max(axis=1) + (1.0 - eta) * err.mean(axis=1)
    m = np.asarray(mask)
    if m.dtype != np.bool_ or m.shape != err.shape:
        raise ValueError(f"mask must be a bool array of shape {err.shape}, got {m.dtype} {m.shape}")
    counts = m.sum(axis=1)
    if np.any(counts == 0):
        raise ValueError("every row of mask needs at least one True step")
    masked = np.where(m, err, 0.0)  # errors are >= 0, so 0 is neutral for max too
    return eta * masked.max(axis=1) + (1.0 - eta) * masked.sum(axis=1) / counts


def missed_adds(storage: Storage, seen: int) -> int:
    """Rows added to `storage` since a sampler had seen `seen` adds.

    Raises:
        RuntimeError: the storage went back in time (restored without its sampler).
    """
    missed = storage.steps_added - seen
    if missed < 0:
        raise RuntimeError(
            "storage.steps_added went backwards; restore the sampler's state together "
            "with the storage's"
        )
    return missed


class PriorityCore:
    """PER bookkeeping over ``capacity`` flat leaves: tree, max priority, beta schedule.

    Shared by `PrioritizedSampler` (one leaf per transition ``t * E + e``) and the sequence
    sampler (one leaf per window start). A leaf of priority 0 is not sampleable.
    """

    def __init__(
        self,
        capacity: int,
        alpha: float,
        beta_start: float,
        beta_steps: int,
        eps: float,
        stratified: bool,
    ) -> None:
        if not (isinstance(alpha, int | float) and 0.0 <= alpha <= 1.0):
            raise ValueError(f"alpha must be in [0, 1], got {alpha!r}")
        if not (isinstance(beta_start, int | float) and 0.0 <= beta_start <= 1.0):
            raise ValueError(f"beta_start must be in [0, 1], got {beta_start!r}")
        beta_steps = check_positive_int(beta_steps, "beta_steps", minimum=0)
        if not (isinstance(eps, int | float) and math.isfinite(eps) and eps > 0.0):
            raise ValueError(f"eps must be a finite number > 0, got {eps!r}")
        if not isinstance(stratified, bool):
            raise TypeError(f"stratified must be a bool, got {type(stratified).__name__}")
        self.alpha = float(alpha)
        self.beta_start = float(beta_start)
        self.beta_steps = beta_steps
        self.eps = float(eps)
        self.stratified = stratified
        self.tree = SumTree(capacity)
        self.max_priority = 1.0  # in p-space, i.e. after (|δ| + eps) ** alpha
        self.step = 0  # sample() calls so far, drives beta

    @property
    def beta(self) -> float:
        """Current IS exponent: linear from ``beta_start`` to 1 over ``beta_steps`` samples."""
        if self.beta_steps == 0:
            return 1.0
        frac = min(1.0, self.step / self.beta_steps)
        return self.beta_start + (1.0 - self.beta_start) * frac

    def set_max(self, leaves: np.ndarray) -> None:
        """Give ``leaves`` the current maximum priority (new or overwritten items)."""
        self.tree.update(leaves, np.full(leaves.shape, self.max_priority))

    def clear(self, leaves: np.ndarray) -> None:
        """Make ``leaves`` unsampleable (priority 0)."""
        self.tree.update(leaves, np.zeros(leaves.shape))

    def priorities_from_td(self, td_abs: object, expected_shape: tuple[int, ...]) -> np.ndarray:
        """Validate ``|δ|`` and map it to ``p = (|δ| + eps) ** alpha`` (float64)."""
        td = np.asarray(td_abs, dtype=np.float64)
        if td.shape != expected_shape:
            raise ValueError(f"priorities must have shape {expected_shape}, got {td.shape}")
        if td.size and not np.all(np.isfinite(td)):
            raise ValueError("priorities (|δ|) must be finite: got NaN or inf")
        if td.size and np.any(td < 0.0):
            raise ValueError("priorities (|δ|) must be >= 0: got a negative value")
        return np.power(td + self.eps, self.alpha)

    def update(self, leaves: np.ndarray, p: np.ndarray) -> None:
        """Write priorities ``p`` (already in p-space) and raise the running maximum."""
        if leaves.size == 0:
            return
        self.tree.update(leaves, p)
        self.max_priority = max(self.max_priority, float(p.max()))

    def sample(self, batch_size: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Draw ``batch_size`` leaves ∝ priority -> ``(leaves (B,) int64, weights (B,) f32)``.

        Advances the beta schedule by one step after drawing.
        """
        total = self.tree.total
        if total <= 0.0:
            raise ValueError("no sampleable items (total priority is 0)")
        if self.stratified:
            u = (np.arange(batch_size) + rng.random(batch_size)) * (total / batch_size)
            u = np.minimum(u, total)  # guard the rounding of the last slice
        else:
            u = rng.random(batch_size) * total
        leaves = self.tree.find_prefix_sum(u)
        p = self.tree.get(leaves)
        # Global max weight: (N P(i))^-β / (N P_min)^-β = (p_i / p_min)^-β.
        weights = np.power(p / self.tree.min, -self.beta).astype(np.float32)
        self.step += 1
        return leaves, weights

    def state_dict(self) -> dict[str, Any]:
        """Hyperparameters (for a consistency check), leaves, max priority, beta position."""
        return {
            "alpha": self.alpha,
            "beta_start": self.beta_start,
            "beta_steps": self.beta_steps,
            "eps": self.eps,
            "stratified": self.stratified,
            "leaves": self.tree.leaves(),
            "max_priority": self.max_priority,
            "step": self.step,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore ``state_dict()``; hyperparameters must equal this core's.

        Raises:
            ValueError: missing entries, other hyperparameters, or a leaf array of another size.
        """
        for name in ("alpha", "beta_start", "beta_steps", "eps", "stratified"):
            if name not in state:
                raise ValueError(f"prioritized state is missing {name!r}")
            if state[name] != getattr(self, name):
                raise ValueError(
                    f"prioritized state has {name}={state[name]!r}, this sampler "
                    f"{getattr(self, name)!r}"
                )
        for name in ("leaves", "max_priority", "step"):
            if name not in state:
                raise ValueError(f"prioritized state is missing {name!r}")
        leaves = np.asarray(state["leaves"], dtype=np.float64)
        if leaves.shape != (self.tree.capacity,):
            raise ValueError(
                f"prioritized state has {leaves.shape} leaves, expected ({self.tree.capacity},)"
            )
        max_p = float(state["max_priority"])
        if not (math.isfinite(max_p) and max_p > 0.0):
            raise ValueError(f"max_priority must be finite and > 0, got {max_p}")
        step = check_positive_int(state["step"], "step", minimum=0)
        self.tree.set_all(leaves)
        self.max_priority, self.step = max_p, step


class PrioritizedSampler:
    """Proportional PER over every transition ``(t, e)`` of a `Storage` (see module doc).

    Args:
        storage: the `Storage` to sample from.
        alpha: prioritization exponent in [0, 1] (0 = uniform).
        beta_start: initial IS exponent in [0, 1], annealed linearly to 1.
        beta_steps: number of ``sample`` calls over which beta reaches 1 (0: beta is 1).
        eps: > 0, added to ``|δ|`` so no priority is 0.
        stratified: stratified (default) or i.i.d. draws.

    Call ``on_add()`` after each ``storage.add`` (``sample`` and ``update_priorities`` also
    catch up on adds they missed, by comparing ``storage.steps_added``).
    """

    def __init__(
        self,
        storage: Storage,
        alpha: float = 0.6,
        beta_start: float = 0.4,
        beta_steps: int = 100_000,
        eps: float = 1e-6,
        *,
        stratified: bool = True,
    ) -> None:
        if not isinstance(storage, Storage):
            raise TypeError(f"storage must be a Storage, got {type(storage).__name__}")
        self.storage = storage
        self._core = PriorityCore(storage.capacity, alpha, beta_start, beta_steps, eps, stratified)
        self._seen = 0  # storage.steps_added already given priorities
        self.on_add()

    # ------------------------------------------------------------------ read-only views
    @property
    def alpha(self) -> float:
        """Prioritization exponent."""
        return self._core.alpha

    @property
    def eps(self) -> float:
        """Constant added to ``|δ|``."""
        return self._core.eps

    @property
    def beta(self) -> float:
        """IS exponent the next ``sample`` uses."""
        return self._core.beta

    @property
    def step(self) -> int:
        """Number of ``sample`` calls so far (the beta schedule's clock)."""
        return self._core.step

    def set_schedule_step(self, step: int) -> None:
        """Move the beta schedule's clock to ``step`` sample calls (a resume whose replay,
        and so whose priorities, were not saved keeps only this)."""
        self._core.step = check_positive_int(step, "step", minimum=0)

    @property
    def max_priority(self) -> float:
        """Largest priority ``p`` seen so far (what new items get); starts at 1."""
        return self._core.max_priority

    @property
    def tree(self) -> SumTree:
        """The sum tree over flat leaves ``t * E + e`` (for inspection; do not write)."""
        return self._core.tree

    # ------------------------------------------------------------------ hooks
    def on_add(self) -> None:
        """Give rows written since the last call the maximum priority.

        Raises:
            RuntimeError: the storage went back in time (restored without this sampler).
        """
        added = self.storage.steps_added
        missed = missed_adds(self.storage, self._seen)
        if missed == 0:
            return
        cap, num_envs = self.storage.capacity_steps, self.storage.num_envs
        rows = (self.storage.cursor - 1 - np.arange(min(missed, cap), dtype=np.int64)) % cap
        leaves = (rows[:, None] * num_envs + np.arange(num_envs, dtype=np.int64)).ravel()
        self._core.set_max(leaves)
        self._seen = added

    # ------------------------------------------------------------------ sampling
    def sample(self, batch_size: int, rng: np.random.Generator) -> SampleBatch:
        """Draw ``batch_size`` transitions with probability ``P(i)`` and IS weights ``w_i``.

        Raises:
            ValueError: empty storage or ``batch_size < 1``.
            TypeError: ``rng`` is not a ``np.random.Generator``.
        """
        batch_size = check_positive_int(batch_size, "batch_size")
        check_rng(rng)
        self.on_add()
        if len(self.storage) == 0:
            raise ValueError("cannot sample from an empty storage")
        leaves, weights = self._core.sample(batch_size, rng)
        num_envs = self.storage.num_envs
        return SampleBatch(t_idx=leaves // num_envs, e_idx=leaves % num_envs, weights=weights)

    def update_priorities(self, t_idx: object, e_idx: object, priorities: object) -> None:
        """Set priorities of sampled items from their TD magnitudes.

        Args:
            t_idx: ``(B,)`` rows, e_idx: ``(B,)`` envs (as returned by ``sample``).
            priorities: ``(B,)`` ``|δ|`` (mean over the k critics), not ``p``: the sampler
                applies ``(|δ| + eps) ** alpha``. Duplicates: the last one wins.

        Raises:
            ValueError: shapes differ, indices out of range or on unfilled rows, or
                ``|δ|`` negative, NaN or infinite.
            TypeError: non-integer indices.
        """
        self.on_add()
        t = as_index_array(t_idx, "t_idx")
        e = as_index_array(e_idx, "e_idx")
        if t.ndim != 1 or e.shape != t.shape:
            raise ValueError(f"t_idx and e_idx must be equal 1-D shapes, got {t.shape}, {e.shape}")
        p = self._core.priorities_from_td(priorities, t.shape)
        if t.size and (t.min() < 0 or t.max() >= self.storage.steps_filled):
            raise ValueError(f"t_idx must lie in filled rows [0, {self.storage.steps_filled})")
        if e.size and (e.min() < 0 or e.max() >= self.storage.num_envs):
            raise ValueError(f"e_idx must lie in [0, {self.storage.num_envs})")
        self._core.update(t * self.storage.num_envs + e, p)

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict[str, Any]:
        """Tree leaves, max priority, beta position, hyperparameters and the add counter."""
        return {"kind": "prioritized", "seen": self._seen, **self._core.state_dict()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore ``state_dict()`` (load the storage's state alongside).

        Raises:
            ValueError: another sampler kind, other hyperparameters or another size.
        """
        if state.get("kind") != "prioritized":
            raise ValueError(
                f"expected a prioritized sampler state, got kind {state.get('kind')!r}"
            )
        seen = check_positive_int(state.get("seen"), "seen", minimum=0)
        self._core.load_state_dict(state)
        self._seen = seen
