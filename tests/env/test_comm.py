"""Communication range and the egocentric coverage map against literal one-env readings of
the rules in covermarl/env/comm.py."""

from __future__ import annotations

import numpy as np
import pytest

from covermarl.env import CoverageCore, EnvConfig
from covermarl.env.comm import CoverageMapper, components

SMALL = EnvConfig(height=8, width=9, n_static_obstacles=10, n_agents=4, max_steps=25,
                  n_dynamic_obstacles=2, window=5)  # fmt: skip


class LiteralKnowledge:
    """The rules of `TeamKnowledge` for one env, read literally: lists of per-agent maps,
    a breadth-first search over the range graph, cell-by-cell maxima."""

    def __init__(self, h: int, w: int, k: int, r: int) -> None:
        self.h, self.w, self.k, self.r = h, w, k, r
        self.maps = [[[0] * w for _ in range(h)] for _ in range(k)]
        self.transfers = 0  # cells a merge raised in some agent's map

    def reset(self, pos: list[tuple[int, int]]) -> None:
        self.maps = [[[0] * self.w for _ in range(self.h)] for _ in range(self.k)]
        for i, (r, c) in enumerate(pos):
            self.maps[i][r][c] = 1
        self.merge(pos)

    def step(self, moved: list[bool], pos: list[tuple[int, int]]) -> None:
        for i, (r, c) in enumerate(pos):
            if moved[i]:
                self.maps[i][r][c] = min(self.maps[i][r][c] + 1, 255)
        self.merge(pos)

    def merge(self, pos: list[tuple[int, int]]) -> None:
        seen: set[int] = set()
        for start in range(self.k):
            if start in seen:
                continue
            comp, todo = [start], [start]
            seen.add(start)
            while todo:
                i = todo.pop()
                for j in range(self.k):
                    near = max(abs(pos[i][0] - pos[j][0]), abs(pos[i][1] - pos[j][1])) <= self.r
                    if j not in seen and near:
                        seen.add(j)
                        comp.append(j)
                        todo.append(j)
            for r in range(self.h):
                for c in range(self.w):
                    best = max(self.maps[i][r][c] for i in comp)
                    for i in comp:
                        self.transfers += self.maps[i][r][c] < best
                        self.maps[i][r][c] = best

    def window(self, i: int, pos: tuple[int, int], z: int) -> np.ndarray:
        out = np.zeros((z, z), dtype=np.uint8)
        for a in range(z):
            for b in range(z):
                r, c = pos[0] + a - z // 2, pos[1] + b - z // 2
                if 0 <= r < self.h and 0 <= c < self.w:
                    out[a, b] = self.maps[i][r][c]
        return out


def positions(core: CoverageCore, e: int) -> list[tuple[int, int]]:
    return [(int(r), int(c)) for r, c in core.world.agent_pos[e]]


def play(cfg: EnvConfig, steps: int, num_envs: int = 3, seed: int = 0):
    """Yield (core, result or None) for a reset and `steps` random allowed steps."""
    core = CoverageCore(cfg, num_envs)
    obs = core.reset(seed)
    yield core, None
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        res = core.step((rng.random(obs.mask.shape) * obs.mask).argmax(-1))
        obs = res.obs
        yield core, res


@pytest.mark.parametrize("comm_range", [0, 1, 2, 4])
def test_visit_channel_equals_the_literal_rules(comm_range: int) -> None:
    cfg = SMALL.replace(comm_range=comm_range)
    refs: list[LiteralKnowledge] = []
    for core, res in play(cfg, steps=70):
        obs = core.last_obs
        for e in range(core.num_envs):
            pos = positions(core, e)
            if res is None:
                refs.append(LiteralKnowledge(cfg.height, cfg.width, cfg.n_agents, comm_range))
                refs[e].reset(pos)
            elif e in res.done_idx:
                refs[e].reset(pos)  # autoreset: the new episode's starts
            else:
                refs[e].step(res.moved[e].tolist(), pos)
            for i in range(cfg.n_agents):
                want = refs[e].window(i, pos[i], cfg.window)
                np.testing.assert_array_equal(obs.grid[e, i, 2], want)
            maps = np.array(refs[e].maps)
            truth = np.minimum(core.world.visits[e], 255)
            assert (maps <= truth).all()
    transfers = sum(r.transfers for r in refs)
    assert (transfers > 0) == (comm_range > 0)


def test_whole_team_range_is_the_shared_channel() -> None:
    big = SMALL.replace(comm_range=max(SMALL.height, SMALL.width) - 1)
    for (a, ra), (b, rb) in zip(play(SMALL, 60), play(big, 60), strict=True):
        np.testing.assert_array_equal(a.last_obs.grid, b.last_obs.grid)
        np.testing.assert_array_equal(a.last_obs.state_grid, b.last_obs.state_grid)
        if ra is not None:
            np.testing.assert_array_equal(ra.reward, rb.reward)


def test_range_zero_shows_own_visits_only() -> None:
    cfg = SMALL.replace(comm_range=0, n_dynamic_obstacles=0)
    own = None
    for core, res in play(cfg, 20, num_envs=1):
        pos = core.world.agent_pos[0]
        if res is None:
            own = np.zeros((cfg.n_agents, cfg.height, cfg.width), dtype=int)
            own[np.arange(cfg.n_agents), pos[:, 0], pos[:, 1]] = 1
        elif res.done_idx.size == 0:
            own[np.arange(cfg.n_agents), pos[:, 0], pos[:, 1]] += res.moved[0]
        else:
            break
    assert own is not None
    assert core._knowledge is not None
    np.testing.assert_array_equal(core._knowledge.grid()[0], own)


def test_components_relay_through_teammates() -> None:
    pos = np.array([[[0, 0], [0, 2], [0, 4], [5, 5]]])
    label, size = components(pos, 2)
    assert label.tolist() == [[0, 0, 0, 3]] and size.tolist() == [[3, 3, 3, 1]]
    label, _ = components(pos, 1)
    assert label.tolist() == [[0, 1, 2, 3]]


def literal_coverage_map(covered: np.ndarray, static: np.ndarray, pos: tuple[int, int],
                         g: int, b: int) -> np.ndarray:  # fmt: skip
    """Blocks of b x b cells from the top-left corner; the G x G around the agent's block."""
    h, w = static.shape
    out = np.zeros((2, g, g), dtype=np.float64)
    for i in range(g):
        for j in range(g):
            br, bc = pos[0] // b + i - g // 2, pos[1] // b + j - g // 2
            for r in range(br * b, br * b + b):
                for c in range(bc * b, bc * b + b):
                    if 0 <= r < h and 0 <= c < w and br >= 0 and bc >= 0:
                        out[0, i, j] += covered[r, c]
                        out[1, i, j] += not static[r, c]
    return out / (b * b)


@pytest.mark.parametrize(("comm_range", "g"), [(None, 3), (None, 5), (1, 3), (0, 5)])
def test_coverage_map_equals_the_literal_blocks(comm_range: int | None, g: int) -> None:
    cfg = SMALL.replace(coverage_map=g, comm_range=comm_range)
    mapper = CoverageMapper(g, cfg.height, cfg.width)
    assert max(mapper.rows, mapper.cols) <= g // 2 + 1  # every block in view from anywhere
    for core, _ in play(cfg, 40, num_envs=2):
        cm = core.last_obs.coverage_map
        assert cm.shape == (2, cfg.n_agents, 2, g, g)
        for e in range(2):
            for i, p in enumerate(positions(core, e)):
                if comm_range is None:
                    covered = core.world.visits[e] > 0
                else:
                    assert core._knowledge is not None
                    covered = core._knowledge.grid()[e, i] > 0
                want = literal_coverage_map(covered, core.world.static[e], p, g, mapper.block)
                np.testing.assert_allclose(cm[e, i], want, rtol=1e-6)
        # every cell is in view: the free fractions add up to the free cells
        free = cm[:, 0, 1].sum((-1, -2)) * mapper.block**2
        np.testing.assert_allclose(free, core.world.free_cells, rtol=1e-5)


def test_defaults_leave_the_new_parts_off() -> None:
    core = CoverageCore(SMALL, 2)
    obs = core.reset(0)
    assert core._knowledge is None and core._mapper is None
    assert obs.coverage_map.shape == (2, SMALL.n_agents, 2, 0, 0)
    assert obs.select(np.array([1])).coverage_map.shape == (1, SMALL.n_agents, 2, 0, 0)


def test_state_dict_keeps_the_visit_maps() -> None:
    cfg = SMALL.replace(comm_range=1, coverage_map=5)
    a = CoverageCore(cfg, 3)
    obs = a.reset(4)
    rng = np.random.default_rng(4)
    for _ in range(15):
        obs = a.step((rng.random(obs.mask.shape) * obs.mask).argmax(-1)).obs
    b = CoverageCore(cfg, 3)
    b.load_state_dict(a.state_dict())
    for _ in range(20):
        act = (rng.random(obs.mask.shape) * obs.mask).argmax(-1)
        ra, rb = a.step(act), b.step(act)
        np.testing.assert_array_equal(ra.obs.grid, rb.obs.grid)
        np.testing.assert_array_equal(ra.obs.coverage_map, rb.obs.coverage_map)
        obs = ra.obs
    with pytest.raises(ValueError, match="visit maps"):
        CoverageCore(cfg, 3).load_state_dict(CoverageCore(SMALL, 3).state_dict())


def test_config_checks() -> None:
    from covermarl.config_io import ConfigError

    with pytest.raises(ConfigError, match="comm_range"):
        EnvConfig(comm_range=-1)
    with pytest.raises(ConfigError, match="coverage_map"):
        EnvConfig(coverage_map=4)
