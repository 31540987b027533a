"""Seed streams. Training and evaluation seeds never meet.

Every training env seed is even and every evaluation seed odd, for any base seed, so a
held-out evaluation map can never come from a training seed stream (the core derives each
map from its env seed by hashing, see `covermarl.env.rng`).
"""

from __future__ import annotations

_SPAN = 1 << 32  # seeds per base seed and stream


def _stream(base: int, n: int, start: int, parity: int) -> list[int]:
    if base < 0 or n < 0 or start < 0:
        raise ValueError(f"base, n and start must be >= 0, got {base}, {n}, {start}")
    if start + n > _SPAN:
        raise ValueError(f"a stream holds at most {_SPAN} seeds")
    return [2 * (base * _SPAN + start + i) + parity for i in range(n)]


def train_seeds(base: int, n: int, start: int = 0) -> list[int]:
    """n training env seeds of base seed `base`, beginning at index `start` (all even)."""
    return _stream(base, n, start, 0)


def eval_seeds(base: int, n: int, start: int = 0) -> list[int]:
    """n held-out evaluation seeds of base seed `base` (all odd)."""
    return _stream(base, n, start, 1)
