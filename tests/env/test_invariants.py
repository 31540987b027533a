"""Invariant fuzz over random configs, batch == singles, seeding and map generation."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest
from env_helpers import naive_mask, naive_state_grid, naive_window
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from covermarl.env import CoverageCore, EnvConfig, Observation, StepResult
from covermarl.env import observations as O
from covermarl.env.maps import generate_static


def random_actions(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(E,k) uniformly random allowed actions for mask (E,k,5)."""
    u = rng.random(mask.shape)
    u[~mask] = -1.0
    return u.argmax(-1)


@st.composite
def configs(draw: st.DrawFn) -> EnvConfig:
    h = draw(st.integers(2, 8))
    w = draw(st.integers(2, 9))
    n_static = draw(st.integers(0, (h * w) // 4))
    free = h * w - n_static
    k = draw(st.integers(1, min(4, free)))
    m = draw(st.integers(0, min(3, free - k)))
    battery = draw(st.sampled_from([None, 0.5, 2.0]))
    return EnvConfig(
        height=h,
        width=w,
        n_static_obstacles=n_static,
        map_generator=draw(st.sampled_from(["random", "warehouse"])),
        n_agents=k,
        n_dynamic_obstacles=m,
        max_steps=draw(st.integers(1, 25)),
        observation=draw(st.sampled_from(["pil", "etr"])),
        window=draw(st.sampled_from([3, 5, 7])),
        battery_capacity=battery,
        d_margin=draw(st.integers(0, 2)),
    )


def check_state(core: CoverageCore, obs: Observation) -> None:
    """Everything the observation says equals an independent recomputation from the world."""
    w, cfg = core.world, core.config
    e_count, k = w.agent_pos.shape[:2]
    for e in range(e_count):
        agents = [tuple(p) for p in w.agent_pos[e]]
        dyn = [tuple(p) for p in w.dyn_pos[e]]
        assert len(set(agents)) == k and len(set(dyn)) == len(dyn)
        assert not set(agents) & set(dyn)
        for r, c in agents + dyn:
            assert 0 <= r < core.height and 0 <= c < core.width and not w.static[e, r, c]
        assert w.covered[e] == (w.visits[e] > 0).sum()
        assert w.free_cells[e] == (~w.static[e]).sum()
        assert not (w.visits[e] > 0)[w.static[e]].any()
        assert np.array_equal(obs.state_grid[e], naive_state_grid(core, e))
        for i in range(k):
            window = naive_window(core, e, i)
            if cfg.observation == "etr":
                assert np.array_equal(obs.grid[e, i], window)
            else:
                code = np.where(window[0] == 1, 3, np.where(window[0] == 2, 2, window[1]))
                assert np.array_equal(obs.grid[e, i, 0], code)
            # the window is a crop of the global state (static outside the grid)
            assert np.array_equal(naive_mask(core, e, i), obs.mask[e, i])
            r, c = agents[i]
            pos = [r / max(core.height - 1, 1), c / max(core.width - 1, 1)]
            assert obs.vector[e, i, :2] == pytest.approx(pos)
    # the straightforward reference functions of `observations` agree with the fast paths
    pad, canvas = core.pad, core.padded_canvas()
    assert np.array_equal(obs.state_grid, O.global_state_grid(canvas, w.agent_pos, pad))
    move_ok = O.move_table(canvas, pad)
    assert np.array_equal(obs.mask, O.action_masks(move_ok, w.agent_pos, w.alive))
    etr = O.crop_windows(canvas, w.agent_pos, core.window, pad)
    assert np.array_equal(obs.grid, etr if cfg.observation == "etr" else O.pil_codes(etr))
    pos = O.normalised_positions(w.agent_pos, core.height, core.width)
    assert np.array_equal(obs.vector[..., :2], pos)
    assert obs.grid.dtype == np.uint8 and obs.vector.dtype == np.float32
    assert ((obs.vector >= 0) & (obs.vector <= 1)).all()
    assert ((obs.state_vector >= 0) & (obs.state_vector <= 1)).all()


def check_step(
    core: CoverageCore, before: dict[str, np.ndarray], actions: np.ndarray, r: StepResult
) -> None:
    """Rewards and moves of a step against the world before it (envs that did not reset)."""
    w, cfg = core.world, core.config
    assert np.isfinite(r.reward_terms).all()
    assert np.allclose(r.reward, r.reward_terms.sum(-1), atol=1e-5)
    for e in np.flatnonzero(~r.done):
        moved = (w.agent_pos[e] != before["pos"][e]).any(-1)
        assert np.array_equal(moved, r.moved[e])
        v = before["visits"][e][w.agent_pos[e, :, 0], w.agent_pos[e, :, 1]]
        cover = np.where(moved & (v == 0), cfg.reward_cover, 0.0)
        over = np.where(moved & (v > 0), -np.minimum(0.5 * v**1.5, 5.0), 0.0)
        assert np.allclose(r.reward_terms[e, :, 0], cover)
        assert np.allclose(r.reward_terms[e, :, 1], over, atol=1e-5)
        alive = before["alive"][e]
        energy = np.where(actions[e] == 4, -cfg.lambda3, -cfg.lambda1) * alive
        assert np.allclose(r.reward_terms[e, :, 2], energy)
        assert set(np.unique(r.reward_terms[e, :, 3])) <= {0.0, -1.0, -10.0}
        # a failed attempt is a -10 collision; nobody moves into an occupied cell
        attempted = (actions[e] != 4) & alive
        assert np.array_equal(r.collided[e], attempted & ~moved)
        assert np.array_equal(r.reward_terms[e, :, 3] == -10, r.collided[e])
        assert (w.visits[e].sum() - before["visits"][e].sum()) == moved.sum()
        # -1: an active agent, not collided, with an obstacle in its window within d_margin
        half = cfg.window // 2
        for i in range(cfg.n_agents):
            near = any(
                max(abs(dr), abs(dc)) <= half and abs(dr) + abs(dc) <= cfg.d_margin
                for dr, dc in (w.dyn_pos[e] - w.agent_pos[e, i]).tolist()
            )
            expected = alive[i] and near and not r.collided[e, i]
            assert r.near_obstacle[e, i] == expected
            assert (r.reward_terms[e, i, 3] == -1) == expected


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cfg=configs(), seed=st.integers(0, 2**32), steps=st.integers(1, 40))
def test_invariants_hold_on_random_configs(cfg: EnvConfig, seed: int, steps: int) -> None:
    core = CoverageCore(cfg, num_envs=2)
    obs = core.reset(seed)
    check_state(core, obs)
    rng = np.random.default_rng(seed)
    coverage = core.world.coverage.copy()
    moves = np.zeros(2, dtype=np.int64)
    for _ in range(steps):
        w = core.world
        before = {"pos": w.agent_pos.copy(), "visits": w.visits.copy(), "alive": w.alive.copy()}
        actions = random_actions(obs.mask, rng)
        r = core.step(actions)
        check_step(core, before, actions, r)
        moves += r.moved.sum(-1)
        # coverage never drops within an episode; visit totals = k starts + moves
        cont = ~r.done
        assert (r.coverage[cont] >= coverage[cont]).all()
        assert np.array_equal(core.world.visits.sum((1, 2))[cont], cfg.n_agents + moves[cont])
        moves[r.done] = 0
        coverage = core.world.coverage.copy()
        obs = r.obs
        assert np.array_equal(obs.first, r.done)
        check_state(core, obs)


def run_episodes(core: CoverageCore, seeds: list[int], steps: int, action_seed: int) -> list:
    """Trace of every output of `steps` steps with random allowed actions."""
    obs = core.reset(seeds)
    rng = np.random.default_rng(action_seed)
    trace = [obs.copy()]
    for _ in range(steps):
        r = core.step(random_actions(obs.mask, rng))
        trace.append(r)
        obs = r.obs
    return trace


@pytest.mark.parametrize(
    "cfg",
    [
        EnvConfig(
            height=5,
            width=6,
            n_static_obstacles=5,
            n_agents=3,
            n_dynamic_obstacles=2,
            max_steps=12,
            window=5,
            battery_capacity=0.6,
        ),
        EnvConfig(
            height=4,
            width=4,
            n_static_obstacles=2,
            n_agents=2,
            max_steps=30,
            observation="pil",
            window=3,
        ),
    ],
)
def test_batched_core_equals_single_envs_over_autoresets(cfg: EnvConfig) -> None:
    seeds = [3, 11, 12, 40]
    batch = CoverageCore(cfg, num_envs=4)
    obs = batch.reset(seeds)
    singles = [CoverageCore(cfg, num_envs=1) for _ in seeds]
    single_obs = [s.reset(seed) for s, seed in zip(singles, seeds, strict=True)]
    rng = np.random.default_rng(0)
    resets = 0
    for _ in range(60):
        actions = random_actions(obs.mask, rng)
        r = batch.step(actions)
        resets += r.done_idx.size
        for i, s in enumerate(singles):
            for name, v in single_obs[i].__dict__.items():
                assert np.array_equal(getattr(obs, name)[i], v[0]), name
            ri = s.step(actions[i : i + 1])
            for name in (
                "reward",
                "reward_terms",
                "terminated",
                "truncated",
                "coverage",
                "moved",
                "collided",
                "near_obstacle",
                "energy",
                "depleted",
            ):
                assert np.array_equal(getattr(r, name)[i], getattr(ri, name)[0]), name
            if i in r.done_idx:
                row = int(np.flatnonzero(r.done_idx == i)[0])
                assert np.array_equal(r.final_obs.grid[row], ri.final_obs.grid[0])
            for name, v in s.world.__dict__.items():
                assert np.array_equal(getattr(batch.world, name)[i], v[0]), name
            single_obs[i] = ri.obs
        obs = r.obs
    assert resets >= 8  # several episodes per env were compared


def trace_equal(a: list, b: list) -> bool:
    """Two traces of `run_episodes` are identical in every array."""

    def arrays(x: object) -> list[np.ndarray]:
        out = []
        for v in x.__dict__.values():
            out.extend(arrays(v) if hasattr(v, "__dict__") else [v])
        return out

    return all(
        all(np.array_equal(u, v) for u, v in zip(arrays(x), arrays(y), strict=True))
        for x, y in zip(a, b, strict=True)
    )


def test_same_seed_same_episodes_different_seed_different_maps() -> None:
    cfg = EnvConfig(
        height=6, width=6, n_static_obstacles=6, n_agents=2, n_dynamic_obstacles=2, max_steps=10
    )
    a = run_episodes(CoverageCore(cfg, 3), [1, 2, 3], 35, action_seed=9)
    b = run_episodes(CoverageCore(cfg, 3), [1, 2, 3], 35, action_seed=9)
    assert trace_equal(a, b)
    first = CoverageCore(cfg, 2)
    first.reset([1, 2])
    other = CoverageCore(cfg, 2)
    other.reset([101, 102])
    assert not np.array_equal(first.world.static, other.world.static)
    assert not np.array_equal(first.world.static[0], first.world.static[1])
    # a new episode of the same env draws a new map
    before = first.world.static[0].copy()
    first.reset()
    assert not np.array_equal(before, first.world.static[0])


def flood_connected(free: np.ndarray) -> bool:
    """Independent BFS: the True cells of free (H,W) are one 4-connected region."""
    cells = list(zip(*np.nonzero(free), strict=True))
    if not cells:
        return False
    seen = {cells[0]}
    todo = deque([cells[0]])
    while todo:
        r, c = todo.popleft()
        for rr, cc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            inside = 0 <= rr < free.shape[0] and 0 <= cc < free.shape[1]
            if inside and free[rr, cc] and (rr, cc) not in seen:
                seen.add((rr, cc))
                todo.append((rr, cc))
    return len(seen) == len(cells)


@pytest.mark.parametrize(
    ("generator", "h", "w", "n"),
    [
        ("random", 10, 10, 15),
        ("random", 20, 20, 40),
        ("random", 7, 13, 30),
        ("warehouse", 20, 20, 60),
        ("warehouse", 9, 14, 20),
    ],
)
def test_generated_maps_are_connected_and_have_the_obstacle_count(
    generator: str, h: int, w: int, n: int
) -> None:
    cfg = EnvConfig(height=h, width=w, n_static_obstacles=n, map_generator=generator)  # type: ignore[arg-type]
    keys = np.arange(40, dtype=np.uint64) * np.uint64(7919)
    static = generate_static(cfg, keys, np.zeros(40, dtype=np.int64))
    assert (static.sum((1, 2)) == n).all()
    assert all(flood_connected(~s) for s in static)
    assert len({s.tobytes() for s in static}) == 40
    again = generate_static(cfg, keys, np.zeros(40, dtype=np.int64))
    assert np.array_equal(static, again)


def test_any_python_int_seeds_an_env_like_a_single_env() -> None:
    cfg = EnvConfig(height=5, width=5, n_static_obstacles=4, n_agents=2)
    seeds = [-3, 2**70 + 1, 0]
    batch = CoverageCore(cfg, num_envs=3)
    batch.reset(seeds)
    for i, seed in enumerate(seeds):
        single = CoverageCore(cfg, num_envs=1)
        single.reset(seed)
        assert np.array_equal(batch.world.static[i], single.world.static[0])
        assert np.array_equal(batch.world.agent_pos[i], single.world.agent_pos[0])
