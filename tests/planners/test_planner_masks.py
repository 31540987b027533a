"""Every planner stays inside the action mask over fuzzed maps (sizes, agents, obstacles,
dynamic obstacles, batteries, auto-resets onto new maps)."""

import numpy as np
import pytest

from covermarl.env import NOOP, CoverageCore, EnvConfig
from covermarl.planners import PLANNERS, make_planner


def fuzzed_configs(n: int, seed: int) -> list[EnvConfig]:
    """n random small configs; the core raises on a masked action (invalid_action=raise)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        h, w = (int(x) for x in rng.integers(2, 9, size=2))
        cells = h * w
        n_static = int(rng.integers(0, cells // 5 + 1))
        k = int(rng.integers(1, 5))
        m = int(rng.integers(0, 4))
        if k + m > cells - n_static:
            continue
        out.append(
            EnvConfig(
                height=h,
                width=w,
                n_static_obstacles=n_static,
                n_agents=k,
                n_dynamic_obstacles=m,
                max_steps=int(rng.integers(5, 25)),
                window=int(rng.choice([3, 5, 7])),
                battery_capacity=[None, 0.5, 1.5][int(rng.integers(3))],
                idle_drain=float(rng.choice([0.0, 0.05])),
                invalid_action="raise",
            )
        )
    return out


@pytest.mark.parametrize("name", PLANNERS)
def test_planners_never_pick_masked_actions(name: str) -> None:
    for i, cfg in enumerate(fuzzed_configs(10, seed=7)):
        core = CoverageCore(cfg, num_envs=3)  # auto-reset: new maps mid-batch
        obs = core.reset(100 * i)
        planner = make_planner(name, cfg, seed=i)
        episodes = 0
        for _ in range(40):
            actions = planner.act(obs, core.world)
            assert actions.shape == (3, cfg.n_agents) and actions.dtype == np.int64
            allowed = np.take_along_axis(obs.mask, actions[..., None], -1)[..., 0]
            assert allowed.all(), f"{name} picked a masked action on {cfg}"
            # an agent with an empty battery may only NoOp
            assert (actions[~core.world.alive] == NOOP).all()
            res = core.step(actions)  # raises on a masked action too
            episodes += res.done_idx.size
            obs = res.obs
        assert episodes > 0  # the run crossed at least one auto-reset


def test_empty_batteries_only_noop() -> None:
    # one move empties a battery (capacity 0.1 < lambda1 = 0.11): then only NoOp is allowed
    cfg = EnvConfig(height=5, width=5, n_static_obstacles=0, n_agents=2, battery_capacity=0.1,
                    max_steps=20)  # fmt: skip
    for name in PLANNERS:
        core = CoverageCore(cfg, num_envs=2, autoreset=False)
        obs = core.reset(5)
        planner = make_planner(name, cfg)
        for _ in range(6):
            res = core.step(planner.act(obs, core.world))
            obs = res.obs
        assert not core.world.alive.any(), name  # every agent tried a move, then stopped
        assert (planner.act(obs, core.world) == NOOP).all()
