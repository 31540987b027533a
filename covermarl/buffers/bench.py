"""Micro-benchmark of the replay samplers (``covermarl bench replay`` calls `bench_replay`)."""

from __future__ import annotations

import time

import numpy as np

from covermarl.buffers.prioritized import PrioritizedSampler
from covermarl.buffers.storage import Storage, check_positive_int
from covermarl.buffers.uniform import UniformSampler

__all__ = ["bench_replay"]

_BENCH_ENVS = 100  # the storage is filled 100 envs per row so filling takes 1e3 adds, not 1e5


def bench_replay(
    capacity: int = 100_000, batch_size: int = 128, repeats: int = 200
) -> dict[str, float]:
    """Time PER ``sample`` and ``update_priorities`` on a full storage of ``capacity`` items.

    The storage (one uint8 per item, ``ceil(capacity / 100)`` rows x 100 envs) is filled and
    given random priorities first; each timed call handles one batch of ``batch_size``.

    Returns:
        ``{"sample_us", "update_us", "uniform_sample_us"}``: median microseconds per batch
        over ``repeats`` calls, plus ``"capacity"`` (items stored) and ``"batch_size"``.

    Raises:
        ValueError / TypeError: non-positive or non-integer arguments.
    """
    capacity = check_positive_int(capacity, "capacity")
    batch_size = check_positive_int(batch_size, "batch_size")
    repeats = check_positive_int(repeats, "repeats")
    num_envs = min(_BENCH_ENVS, capacity)
    steps = -(-capacity // num_envs)
    storage = Storage({"x": ((), np.uint8)}, capacity_steps=steps, num_envs=num_envs)
    row = {"x": np.zeros(num_envs, dtype=np.uint8)}
    for _ in range(steps):
        storage.add(row)
    per = PrioritizedSampler(storage)
    uniform = UniformSampler(storage)
    rng = np.random.default_rng(0)
    t_all, e_all = np.divmod(np.arange(len(storage)), num_envs)
    per.update_priorities(t_all, e_all, rng.exponential(size=len(storage)))

    batches = [per.sample(batch_size, rng) for _ in range(repeats)]  # warm-up and update inputs
    sample_s, update_s, uniform_s = [], [], []
    for batch in batches:
        td = rng.exponential(size=batch_size)
        t0 = time.perf_counter()
        per.sample(batch_size, rng)
        t1 = time.perf_counter()
        per.update_priorities(batch.t_idx, batch.e_idx, td)
        t2 = time.perf_counter()
        uniform.sample(batch_size, rng)
        t3 = time.perf_counter()
        sample_s.append(t1 - t0)
        update_s.append(t2 - t1)
        uniform_s.append(t3 - t2)
    return {
        "sample_us": float(np.median(sample_s) * 1e6),
        "update_us": float(np.median(update_s) * 1e6),
        "uniform_sample_us": float(np.median(uniform_s) * 1e6),
        "capacity": len(storage),
        "batch_size": batch_size,
    }


def _cpu_count() -> int:
    import os

    return os.cpu_count() or 1
