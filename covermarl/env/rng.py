"""Counter-based random numbers: a pure function of (key, counters).

Every random draw of the environment (maps, starts, obstacle walks) is a hash of the env's
key and named counters (episode, purpose, attempt, cell ...). This gives per-env streams
that are vectorized over the batch, and env i of a batch draws exactly what a single env
with the same seed draws. NumPy's `Generator` cannot draw from E independent streams in one
call, hence these few lines (SplitMix64 finaliser, Steele et al. 2014).
"""

from __future__ import annotations

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)

# purposes, so different uses of the same key never share numbers
MAP, STARTS, DYNAMIC = 1, 2, 3


def splitmix64(x: np.ndarray | np.integer | int) -> np.ndarray:
    """uint64 -> uint64 bijective mix (overflow wraps by design)."""
    with np.errstate(over="ignore"):
        z = np.asarray(x, dtype=np.uint64) + _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return np.asarray(z ^ (z >> np.uint64(31)))


def seed_key(seed: int) -> np.uint64:
    """An env key from an integer seed (any Python int; negative ones wrap)."""
    return np.uint64(splitmix64(np.uint64(seed % (1 << 64))))


def hash_u64(key: np.ndarray, *counters: np.ndarray | int) -> np.ndarray:
    """Hash key (D,) with counters broadcasting against it -> uint64 array."""
    h = np.asarray(key, dtype=np.uint64)
    for c in counters:
        h = splitmix64(h ^ splitmix64(np.asarray(c, dtype=np.uint64)))
    return h


def hash_uniform(key: np.ndarray, *counters: np.ndarray | int) -> np.ndarray:
    """Uniform floats in [0, 1) from `hash_u64` (53 random bits)."""
    return (hash_u64(key, *counters) >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))
