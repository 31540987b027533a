"""Fixed agent (and obstacle) starts on generated maps: the generator keeps their cells free
(issue 15, item 4), and maps of configs without fixed starts are unchanged."""

from __future__ import annotations

import numpy as np
import pytest

import covermarl
from covermarl.env import CoverageCore, EnvConfig
from covermarl.env.maps import _scatter, generate_static


def test_reset_option_starts_never_land_on_an_obstacle() -> None:
    env = covermarl.parallel_env(height=6, width=6, n_static_obstacles=4, n_agents=2, window=3)
    for seed in range(200):
        env.reset(seed=seed, options={"agent_starts": [(0, 0), (5, 5)]})
        w = env.core.world
        assert w.agent_pos[0].tolist() == [[0, 0], [5, 5]]
        assert w.static[0].sum() == 4 and not w.static[0, 0, 0] and not w.static[0, 5, 5]


@pytest.mark.parametrize("generator", ["random", "warehouse"])
def test_config_starts_are_kept_free_with_the_obstacle_count(generator: str) -> None:
    starts = ((1, 1), (1, 2), (4, 7))
    cfg = EnvConfig(
        height=8,
        width=9,
        n_static_obstacles=20,
        map_generator=generator,  # type: ignore[arg-type]
        n_agents=3,
        agent_starts=starts,
        n_dynamic_obstacles=1,
        dynamic_starts=((7, 0),),
    )
    keys = np.arange(300, dtype=np.uint64) * np.uint64(104729)
    static = generate_static(cfg, keys, np.zeros(300, dtype=np.int64))
    assert (static.sum((1, 2)) == 20).all()
    for r, c in (*starts, (7, 0)):
        assert not static[:, r, c].any()
    core = CoverageCore(cfg, 64)
    core.reset(0)  # no MapGenerationError on any of them
    assert (core.world.agent_pos == np.array(starts)).all()


def test_keeping_cells_free_changes_only_maps_that_blocked_them() -> None:
    """Every other cell keeps its hash priority: a scatter draw that left the kept cells free
    is the same draw with them kept, and the empty keep is the old generator exactly."""
    keys, eps = np.arange(500, dtype=np.uint64), np.zeros(500, dtype=np.int64)
    keep = np.array([3 * 7 + 3, 0])
    for attempt in range(3):
        plain = _scatter(7, 7, 8, keys, eps, attempt, np.zeros(0, dtype=np.int64))
        kept = _scatter(7, 7, 8, keys, eps, attempt, keep)
        untouched = ~plain.reshape(500, -1)[:, keep].any(1)
        assert 0 < untouched.sum() < 500
        assert np.array_equal(plain[untouched], kept[untouched])
        assert not kept.reshape(500, -1)[:, keep].any() and (kept.sum((1, 2)) == 8).all()
