"""R2D2-style sequence sampling for recurrent (LSTM) training.

A window is ``L = burn_in + seq_len`` consecutive steps of ONE env column of a `Storage`:
rows ``t0, t0 + 1, ..., t0 + L - 1`` (mod capacity) of env ``e``. The learner unrolls the
LSTM from a zero state over the window, uses the first ``burn_in`` steps only to warm up the
hidden state (``loss_mask`` False there) and takes the loss on the last ``seq_len`` steps.

Validity. Only fully valid windows are drawn: every step of the window is stored, in
chronological order, and the window ends at or before the newest row. It never runs past the
write head and never wraps from the newest row onto the oldest (which would stitch two
unrelated stretches of time together). A window start ``t0`` at chronological position
``pos`` (0 = oldest stored row) is valid iff ``pos + L <= steps_filled``.

Episode boundaries. The storage must hold a ``first`` key, shape ``()`` bool per env, True on
the first step of an episode (``Observation.first``). Within one env column consecutive rows
are consecutive env steps, so a window can only contain an episode start at a step whose
``first`` flag is set: the learner zeroes the LSTM state there (gather ``first`` with the
window's indices). Choice: windows are NOT cut at episode starts. Steps after an in-window
reset are computed from a clean state, which is exact; burn-in steps before such a reset are
wasted compute, and a burn-in that crosses a reset hands the training steps an exact hidden
state instead of an approximate one, so nothing is masked beyond the burn-in.

Prioritized windows. One priority per window start ``(t0, e)`` (leaf ``t0 * E + e``): new
valid starts get the maximum priority; starts whose window can no longer be drawn (the ring
overwrote the start row) get priority 0. Update with the R2D2 mix of the window's TD errors,
``combine_td_errors(|δ| (B, T), eta=0.9, mask=loss_mask)`` (mean over agents first). The
formulas, weights and beta schedule are those of `PrioritizedSampler`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from covermarl.buffers.prioritized import PriorityCore, missed_adds
from covermarl.buffers.storage import Storage, as_index_array, check_positive_int, check_rng

__all__ = ["SequenceBatch", "SequenceSampler"]


class SequenceBatch(NamedTuple):
    """Indices of B sampled windows, with loss weights and the burn-in mask.

    Fields:
        t_idx: ``(B, L) int64`` storage rows of each window, in time order.
        e_idx: ``(B,) int64`` env column of each window.
        weights: ``(B,) float32`` IS weights (1 for uniform sampling).
        loss_mask: ``(B, L) bool``, False on the ``burn_in`` leading steps.
    """

    t_idx: np.ndarray
    e_idx: np.ndarray
    weights: np.ndarray
    loss_mask: np.ndarray


class SequenceSampler:
    """Sample windows of ``burn_in + seq_len`` steps of one env stream (see module doc).

    Args:
        storage: a `Storage` with a ``first_key`` entry of shape ``()`` and dtype bool.
        seq_len: steps that carry the loss, ``>= 1``.
        burn_in: leading warm-up steps, ``>= 0``; ``burn_in + seq_len <= capacity_steps``.
        prioritized: proportional PER over window starts (True) or uniform (False).
        alpha, beta_start, beta_steps, eps, stratified: PER settings, as in
            `PrioritizedSampler` (ignored when ``prioritized`` is False).
        first_key: the storage key of the episode-start flags.
    """

    def __init__(
        self,
        storage: Storage,
        seq_len: int,
        burn_in: int = 0,
        prioritized: bool = False,
        *,
        alpha: float = 0.6,
        beta_start: float = 0.4,
        beta_steps: int = 100_000,
        eps: float = 1e-6,
        stratified: bool = True,
        first_key: str = "first",
    ) -> None:
        if not isinstance(storage, Storage):
            raise TypeError(f"storage must be a Storage, got {type(storage).__name__}")
        self.seq_len = check_positive_int(seq_len, "seq_len")
        self.burn_in = check_positive_int(burn_in, "burn_in", minimum=0)
        if not isinstance(prioritized, bool):
            raise TypeError(f"prioritized must be a bool, got {type(prioritized).__name__}")
        if self.window > storage.capacity_steps:
            raise ValueError(
                f"burn_in + seq_len = {self.window} exceeds capacity_steps {storage.capacity_steps}"
            )
        spec = storage.specs.get(first_key)
        if spec is None or spec[0] != () or spec[1] != np.bool_:
            raise ValueError(
                f"storage needs a {first_key!r} key of shape () and dtype bool (episode-start "
                f"flags), got {spec}"
            )
        self.storage = storage
        self.prioritized = prioritized
        self._core = (
            PriorityCore(storage.capacity, alpha, beta_start, beta_steps, eps, stratified)
            if prioritized
            else None
        )
        self._seen = 0
        self._mask_row = np.arange(self.window) >= self.burn_in  # (L,)
        self.on_add()

    # ------------------------------------------------------------------ views
    @property
    def window(self) -> int:
        """L, the window length ``burn_in + seq_len``."""
        return self.burn_in + self.seq_len

    @property
    def num_valid_starts(self) -> int:
        """Number of drawable ``(t0, e)`` window starts: ``max(0, steps_filled - L + 1) * E``."""
        return max(0, self.storage.steps_filled - self.window + 1) * self.storage.num_envs

    @property
    def beta(self) -> float:
        """IS exponent the next ``sample`` uses (1.0 when not prioritized)."""
        return 1.0 if self._core is None else self._core.beta

    def set_schedule_step(self, step: int) -> None:
        """Move the beta schedule's clock to ``step`` sample calls (no-op when uniform)."""
        if self._core is not None:
            self._core.step = check_positive_int(step, "step", minimum=0)

    @property
    def core(self) -> PriorityCore | None:
        """The PER state over window starts (None when uniform); for inspection only."""
        return self._core

    def valid_start_rows(self) -> np.ndarray:
        """Rows that are valid window starts, oldest first: ``(steps_filled - L + 1,) int64``."""
        count = max(0, self.storage.steps_filled - self.window + 1)
        return (
            self.storage.oldest + np.arange(count, dtype=np.int64)
        ) % self.storage.capacity_steps

    # ------------------------------------------------------------------ hooks
    def on_add(self) -> None:
        """Catch up on adds: zero starts on overwritten rows, give new valid starts max priority.

        After ``k`` adds only two sets change: the ``min(k, C)`` rows just written (their old
        windows are gone) and the starts at positions ``(n - L - k, n - L]`` that just became
        valid (their window now ends at or before the newest row); every other start keeps
        its priority.

        Raises:
            RuntimeError: the storage went back in time (restored without this sampler).
        """
        added = self.storage.steps_added
        missed = missed_adds(self.storage, self._seen)
        if missed == 0:
            return
        self._seen = added
        if self._core is None:
            return
        cap, num_envs = self.storage.capacity_steps, self.storage.num_envs
        written = (self.storage.cursor - 1 - np.arange(min(missed, cap), dtype=np.int64)) % cap
        n = self.storage.steps_filled
        lo, hi = max(0, n - self.window - missed + 1), n - self.window  # positions, inclusive
        fresh = (self.storage.oldest + np.arange(lo, hi + 1, dtype=np.int64)) % cap
        envs = np.arange(num_envs, dtype=np.int64)
        zero_leaves = (written[:, None] * num_envs + envs).ravel()
        max_leaves = (fresh[:, None] * num_envs + envs).ravel()
        # Zeros first: a row both just written and freshly valid (possible when L is small)
        # must end with the max priority.
        self._core.clear(zero_leaves)
        self._core.set_max(max_leaves)

    # ------------------------------------------------------------------ sampling
    def sample(self, batch_size: int, rng: np.random.Generator) -> SequenceBatch:
        """Draw ``batch_size`` valid windows (uniform over starts, or ∝ start priority).

        Raises:
            ValueError: fewer than L steps stored, or ``batch_size < 1``.
            TypeError: ``rng`` is not a ``np.random.Generator``.
        """
        batch_size = check_positive_int(batch_size, "batch_size")
        check_rng(rng)
        self.on_add()
        n_starts = self.num_valid_starts
        if n_starts == 0:
            raise ValueError(
                f"need at least L={self.window} stored steps to sample a window, have "
                f"{self.storage.steps_filled}"
            )
        num_envs, cap = self.storage.num_envs, self.storage.capacity_steps
        if self._core is None:
            flat = rng.integers(0, n_starts, size=batch_size, dtype=np.int64)
            t0 = (self.storage.oldest + flat // num_envs) % cap
            e = flat % num_envs
            weights = np.ones(batch_size, dtype=np.float32)
        else:
            leaves, weights = self._core.sample(batch_size, rng)
            t0, e = leaves // num_envs, leaves % num_envs
        t_idx = (t0[:, None] + np.arange(self.window, dtype=np.int64)) % cap  # (B, L)
        loss_mask = np.broadcast_to(self._mask_row, (batch_size, self.window)).copy()
        return SequenceBatch(t_idx=t_idx, e_idx=e, weights=weights, loss_mask=loss_mask)

    def update_priorities(self, t_idx: object, e_idx: object, priorities: object) -> None:
        """Set window-start priorities from combined ``|δ|`` (no-op when uniform).

        Args:
            t_idx: ``(B, L)`` window rows as sampled, or ``(B,)`` start rows.
            e_idx: ``(B,)`` env columns.
            priorities: ``(B,)`` ``|δ|`` per window, e.g. ``combine_td_errors(...)``; the
                sampler applies ``(|δ| + eps) ** alpha``.

        Starts that stopped being valid since sampling (the ring overwrote their row) are
        skipped, so an invalid window never becomes drawable again.

        Raises:
            ValueError: mismatched shapes, out-of-range indices, ``|δ|`` negative/NaN/inf.
            TypeError: non-integer indices.
        """
        if self._core is None:
            return
        self.on_add()
        t = as_index_array(t_idx, "t_idx")
        if t.ndim == 2:
            t = t[:, 0]
        e = as_index_array(e_idx, "e_idx")
        if t.ndim != 1 or e.shape != t.shape:
            raise ValueError(
                f"t_idx (B,) or (B, L) and e_idx (B,) must agree, got {t.shape}, {e.shape}"
            )
        p = self._core.priorities_from_td(priorities, t.shape)
        cap, num_envs = self.storage.capacity_steps, self.storage.num_envs
        if t.size and (t.min() < 0 or t.max() >= cap):
            raise ValueError(f"t_idx must lie in [0, {cap})")
        if e.size and (e.min() < 0 or e.max() >= num_envs):
            raise ValueError(f"e_idx must lie in [0, {num_envs})")
        leaves = t * num_envs + e
        live = self._core.tree.get(leaves) > 0.0
        self._core.update(leaves[live], p[live])

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict[str, Any]:
        """Window settings, the add counter and (if prioritized) the PER state."""
        state: dict[str, Any] = {
            "kind": "sequence",
            "seq_len": self.seq_len,
            "burn_in": self.burn_in,
            "prioritized": self.prioritized,
            "seen": self._seen,
        }
        if self._core is not None:
            state["per"] = self._core.state_dict()
        return state

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore ``state_dict()`` (load the storage's state alongside).

        Raises:
            ValueError: another kind, other window settings, or mismatched PER state.
        """
        if state.get("kind") != "sequence":
            raise ValueError(f"expected a sequence sampler state, got kind {state.get('kind')!r}")
        for name in ("seq_len", "burn_in", "prioritized"):
            if state.get(name) != getattr(self, name):
                raise ValueError(
                    f"sequence state has {name}={state.get(name)!r}, this sampler "
                    f"{getattr(self, name)!r}"
                )
        seen = check_positive_int(state.get("seen"), "seen", minimum=0)
        if self._core is not None:
            if "per" not in state:
                raise ValueError("prioritized sequence state is missing 'per'")
            self._core.load_state_dict(state["per"])
        self._seen = seen
