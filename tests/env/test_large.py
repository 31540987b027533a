"""The core at scale: a 256x256 generated warehouse with 100 agents, a few steps, bounded
memory (traced NumPy allocations; no per-step copies of full maps per agent)."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from covermarl.env import CoverageCore, EnvConfig

LARGE = EnvConfig(height=256, width=256, n_static_obstacles=3000, map_generator="warehouse",
                  n_agents=100, n_dynamic_obstacles=10, max_steps=2000, window=9)  # fmt: skip
E = 2
MB = 1 << 20


def run(cfg: EnvConfig, steps: int) -> tuple[CoverageCore, int, int]:
    """Play `steps` random allowed steps; returns the core, bytes held after reset and the
    largest allocation peak above that during the steps."""
    tracemalloc.start()
    try:
        core = CoverageCore(cfg, E)
        obs = core.reset(0)
        held, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        rng = np.random.default_rng(0)
        for _ in range(steps):
            obs = core.step((rng.random(obs.mask.shape) * obs.mask).argmax(-1)).obs
            w = core.world
            cells = w.agent_pos[..., 0] * cfg.width + w.agent_pos[..., 1]
            assert all(len(set(c.tolist())) == cfg.n_agents for c in cells)
            assert not w.static[
                np.arange(E)[:, None], w.agent_pos[..., 0], w.agent_pos[..., 1]
            ].any()
            assert ((w.visits > 0).sum((1, 2)) == w.covered).all()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return core, held, peak - held


@pytest.mark.timeout(120)
def test_256x256_with_100_agents_default_path() -> None:
    core, held, step_peak = run(LARGE, 15)
    assert core.last_obs.grid.shape == (E, 100, 3, 9, 9)
    # measured 4.9 MB held and 0.7 MB step peak (2 envs): a full (E,k,H,W) uint8 copy
    # would be 13 MB
    assert held < 12 * MB and step_peak < 4 * MB, (held / MB, step_peak / MB)


@pytest.mark.timeout(120)
def test_256x256_with_comm_range_and_coverage_map() -> None:
    cfg = LARGE.replace(comm_range=8, coverage_map=9)
    core, held, step_peak = run(cfg, 10)
    assert core._knowledge is not None
    maps = core._knowledge.maps.nbytes  # the per-agent visit maps the range asks for
    assert core.last_obs.coverage_map.shape == (E, 100, 2, 9, 9)
    # measured 19 MB held (14 MB of maps) and an 8 MB step peak (one merge's gather)
    assert held < maps + 12 * MB and step_peak < maps, (held / MB, step_peak / MB)
