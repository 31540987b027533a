"""Per-env planner state: auto-resets onto new maps, batch-size changes, seeding, and what
each planner is allowed to know."""

import numpy as np
import pytest

from covermarl.env import CoverageCore, EnvConfig, Observation, World
from covermarl.planners import PLANNERS, DarpPlanner, FrontierPlanner, make_planner
from covermarl.planners.greedy import GreedyPlanner
from covermarl.planners.random import RandomPlanner


@pytest.mark.parametrize("name", ["greedy", "frontier", "darp"])
def test_two_episodes_on_new_maps_in_one_batch(name: str) -> None:
    # horizon generous enough that every episode ends by full coverage (termination)
    cfg = EnvConfig(height=6, width=6, n_static_obstacles=6, n_agents=2, max_steps=80)
    core = CoverageCore(cfg, num_envs=2)
    obs = core.reset(31)
    planner = make_planner(name, cfg)
    maps: list[list[np.ndarray]] = [[core.world.static[e].copy()] for e in range(2)]
    ended = [0, 0]
    for _ in range(300):
        res = core.step(planner.act(obs, core.world))
        obs = res.obs
        for e in res.done_idx:
            assert res.terminated[e], f"{name}: env {e} truncated at {res.coverage[e]:.2f}"
            ended[e] += 1
            maps[e].append(core.world.static[e].copy())
        if isinstance(planner, DarpPlanner) and res.done_idx.size:
            planner.act(obs, core.world)  # plans the new maps
            for e in res.done_idx:
                assert np.array_equal(planner.regions(e) >= 0, ~core.world.static[e])
                for i, path in enumerate(planner.paths(e)):
                    assert path[0] == tuple(int(x) for x in core.world.agent_pos[e, i])
        if min(ended) >= 2:
            break
    assert min(ended) >= 2
    for e in range(2):  # the auto-resets really brought new maps
        assert not np.array_equal(maps[e][0], maps[e][1])


@pytest.mark.parametrize("name", PLANNERS)
def test_batch_size_change_and_seeding(name: str) -> None:
    cfg = EnvConfig(height=6, width=6, n_static_obstacles=4, n_agents=3, n_dynamic_obstacles=1)
    runs = []
    for num_envs in (2, 3, 3):
        core = CoverageCore(cfg, num_envs)
        obs = core.reset(9)
        runs.append(make_planner(name, cfg, seed=4).act(obs, core.world))
    assert runs[0].shape == (2, 3) and runs[1].shape == (3, 3)
    assert np.array_equal(runs[1], runs[2])  # same seed, same inputs -> same actions
    # one planner object reused on another batch size starts afresh
    planner = make_planner(name, cfg, seed=4)
    for num_envs in (2, 3):
        core = CoverageCore(cfg, num_envs)
        obs = core.reset(9)
        out = planner.act(obs, core.world)
        assert out.shape == (num_envs, 3)
        assert np.take_along_axis(obs.mask, out[..., None], -1).all()


@pytest.mark.parametrize("name", PLANNERS)
def test_same_seed_same_episode(name: str) -> None:
    cfg = EnvConfig(height=8, width=8, n_static_obstacles=8, n_agents=3, n_dynamic_obstacles=2,
                    max_steps=30)  # fmt: skip
    runs = []
    for _ in range(2):
        core = CoverageCore(cfg, 3)
        obs = core.reset(12)
        planner = make_planner(name, cfg, seed=5)
        acts = []
        for _ in range(45):  # crosses an auto-reset
            acts.append(planner.act(obs, core.world))
            obs = core.step(acts[-1]).obs
        runs.append(np.stack(acts))
    assert np.array_equal(runs[0], runs[1])


def test_world_and_observation_batches_must_agree() -> None:
    cfg = EnvConfig(height=5, width=5, n_static_obstacles=2, n_agents=1)
    small, big = CoverageCore(cfg, 1), CoverageCore(cfg, 2)
    obs = small.reset(0)
    big.reset(0)
    with pytest.raises(ValueError, match="1 envs but the world has 2"):
        GreedyPlanner(cfg).act(obs, big.world)


def test_planner_built_for_another_config_refuses() -> None:
    cfg = EnvConfig(height=5, width=5, n_static_obstacles=2, n_agents=1)
    core = CoverageCore(cfg.replace(width=6), 1)
    obs = core.reset(0)
    for name in ("greedy", "frontier", "darp"):
        with pytest.raises(ValueError, match=r"1 agents on a \(5, 5\) grid"):
            make_planner(name, cfg).act(obs, core.world)


def test_random_is_uniform_over_allowed_actions() -> None:
    cfg = EnvConfig(height=5, width=5, n_static_obstacles=0, n_agents=2)
    core = CoverageCore(cfg, 1)
    base = core.reset(0)
    n = 20000
    mask = np.zeros((n, 2, 5), dtype=bool)
    mask[:, 0] = [True, False, True, False, True]  # 3 allowed
    mask[:, 1] = [False, False, False, False, True]  # NoOp only
    obs = Observation(
        grid=np.zeros((n, 2, 3, 5, 5), np.uint8), vector=np.zeros((n, 2, 4), np.float32),
        mask=mask, state_grid=np.zeros((n, 5, 5, 5), np.uint8),
        state_vector=np.zeros((n, 6), np.float32), first=np.ones(n, bool),
    )  # fmt: skip
    planner = RandomPlanner(cfg, seed=1)
    actions = planner.act(obs, core.world)
    freq = np.bincount(actions[:, 0], minlength=5) / n
    assert np.allclose(freq, [1 / 3, 0, 1 / 3, 0, 1 / 3], atol=0.02)  # 6 sigma ~ 0.02
    assert (actions[:, 1] == 4).all()
    again = RandomPlanner(cfg, seed=1).act(obs, core.world)
    other = RandomPlanner(cfg, seed=2).act(obs, core.world)
    assert np.array_equal(actions, again) and not np.array_equal(actions, other)
    assert base.mask.shape == (1, 2, 5)


def _corridor_world(core: CoverageCore, uncovered: tuple[int, int], walls: bool) -> World:
    """core's 3x9 world with the agent at (1,4), every cell covered but `uncovered`, and
    (optionally) static walls in column 7, far outside the agent's 3x3 window."""
    w = core.world.copy()
    w.agent_pos[0, 0] = (1, 4)
    w.visits[0] = 1
    w.visits[0][uncovered] = 0
    if walls:
        w.static[0, 0, 7] = w.static[0, 2, 7] = True
    return w


def test_frontier_only_uses_what_was_sensed() -> None:
    cfg = EnvConfig(layout=("." * 9,) * 3, n_agents=1, window=3, agent_starts=((1, 4),))
    core = CoverageCore(cfg, 1)
    obs = core.reset(0)
    left = _corridor_world(core, (1, 0), walls=False)
    right = _corridor_world(core, (1, 8), walls=True)
    # greedy knows the whole map: it heads for the one uncovered cell
    assert GreedyPlanner(cfg).act(obs, left)[0, 0] == 2  # Left
    assert GreedyPlanner(cfg).act(obs, right)[0, 0] == 3  # Right
    # frontier sees only columns 3..5: the unseen visits and walls change nothing
    f_left, f_right = FrontierPlanner(cfg), FrontierPlanner(cfg)
    assert np.array_equal(f_left.act(obs, left), f_right.act(obs, right))
    expected = np.zeros((3, 9), dtype=bool)
    expected[:, 3:6] = True
    assert np.array_equal(f_left.known(0), expected)
    # knowledge accumulates as the agent moves
    moved = left.copy()
    moved.agent_pos[0, 0] = (1, 3)
    obs_next = obs.copy()
    obs_next.first[:] = False
    f_left.act(obs_next, moved)
    expected[:, 2] = True
    assert np.array_equal(f_left.known(0), expected)


def test_frontier_rejects_bad_spread() -> None:
    with pytest.raises(ValueError, match="spread_radius"):
        FrontierPlanner(EnvConfig(), spread_radius=-1)
