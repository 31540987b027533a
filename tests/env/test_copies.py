"""pickle / copy.deepcopy / copy.copy of a core or a PettingZoo env play exactly like the
original from the copy point on (fresh, right after reset, mid-episode, across episodes)."""

from __future__ import annotations

import copy
import pickle
from collections.abc import Callable
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from covermarl.env import CoverageCore, EnvConfig, load_env_preset
from covermarl.env.pettingzoo import CoverageParallelEnv

COPIES: dict[str, Callable[[Any], Any]] = {
    "pickle": lambda x: pickle.loads(pickle.dumps(x)),
    "deepcopy": copy.deepcopy,
    "copy": copy.copy,
}


@st.composite
def env_configs(draw: st.DrawFn) -> EnvConfig:
    """Small random configs over every feature that has derived arrays (windows, walks,
    batteries, both observation kinds, per-agent visit maps, coverage maps)."""
    h, w = draw(st.integers(4, 8)), draw(st.integers(4, 8))
    return EnvConfig(
        height=h,
        width=w,
        n_static_obstacles=draw(st.integers(0, h * w // 6)),
        n_agents=draw(st.integers(1, 3)),
        n_dynamic_obstacles=draw(st.integers(0, 2)),
        observation=draw(st.sampled_from(["pil", "etr"])),
        window=draw(st.sampled_from([3, 5, 7, 9])),
        battery_capacity=draw(st.sampled_from([None, 1.0, 3.0])),
        max_steps=draw(st.integers(5, 25)),
        comm_range=draw(st.sampled_from([None, 0, 2])),
        coverage_map=draw(st.sampled_from([0, 3, 5])),
    )


def random_actions(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(E,k) allowed actions drawn from the (E,k,5) mask."""
    u = rng.random(mask.shape) * mask
    return u.argmax(-1).astype(np.int64)


def core_trace(core: CoverageCore, steps: int, seed: int) -> list[np.ndarray]:
    """Every array the core hands out over `steps` seeded random steps."""
    rng = np.random.default_rng(seed)
    out: list[np.ndarray] = [*core.last_obs.__dict__.values()]
    for _ in range(steps):
        r = core.step(random_actions(core.last_obs.mask, rng))
        for name, value in r.__dict__.items():
            out.extend(value.__dict__.values() if name in ("obs", "final_obs") else [value])
        out.extend([core.world.agent_pos.copy(), core.world.visits.copy()])
    return out


def same_arrays(a: list[np.ndarray], b: list[np.ndarray]) -> bool:
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    config=env_configs(),
    num_envs=st.integers(1, 3),
    autoreset=st.booleans(),
    copy_at=st.integers(-1, 30),  # -1: before the first reset
    how=st.sampled_from(sorted(COPIES)),
    seed=st.integers(0, 2**31),
)
def test_core_copy_plays_like_the_original(
    config: EnvConfig, num_envs: int, autoreset: bool, copy_at: int, how: str, seed: int
) -> None:
    core = CoverageCore(config, num_envs=num_envs, autoreset=autoreset)
    if copy_at < 0:
        twin = COPIES[how](core)
        core.reset(seed)
        twin.reset(seed)
    else:
        core.reset(seed)
        core_trace(core, copy_at, seed + 1)
        twin = COPIES[how](core)
    assert twin is not core and twin.world is not core.world
    # 40 steps: several episodes with autoreset (max_steps <= 25), frozen envs without
    assert same_arrays(core_trace(core, 40, seed + 2), core_trace(twin, 40, seed + 2))


def env_trace(env: CoverageParallelEnv, steps: int, seed: int) -> list[Any]:
    """Every output of `steps` seeded random steps; an ended episode is followed by
    `reset()` without a seed (each env continues its own episode sequence)."""
    rng = np.random.default_rng(seed)
    obs = env._agent_obs(env.agents) if env.agents else env.reset()[0]
    out: list[Any] = [obs, env.state()]
    for _ in range(steps):
        if not env.agents:
            out.append(env.reset())
            obs = out[-1][0]
        actions = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents}
        step = env.step(actions)
        obs = step[0]
        out.extend([*step, env.state(), env.core.world.agent_pos.tolist()])
    return out


def same(a: Any, b: Any) -> bool:
    """Deep equality of nested dicts/lists/tuples of arrays and numbers."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return bool(np.array_equal(a, b))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    config=env_configs(),
    copy_at=st.integers(-1, 30),
    how=st.sampled_from(sorted(COPIES)),
    seed=st.integers(0, 2**31),
)
def test_env_copy_plays_like_the_original(
    config: EnvConfig, copy_at: int, how: str, seed: int
) -> None:
    env = CoverageParallelEnv(config=config)
    if copy_at < 0:
        twin = COPIES[how](env)
        env.reset(seed=seed)
        twin.reset(seed=seed)
    else:
        env.reset(seed=seed)
        env_trace(env, copy_at, seed + 1)
        twin = COPIES[how](env)
    assert twin is not env and twin.core is not env.core
    assert same(env_trace(env, 40, seed + 2), env_trace(twin, 40, seed + 2))


def test_copies_of_the_issue_setting_and_the_original_keeps_going() -> None:
    """paper-10x10 ETR w9 (where the bug was found): the copy's visit channel at reset is
    the start cells (it read all zeros), and stepping the copy leaves the original alone."""
    config = load_env_preset("paper-10x10").replace(window=9)
    for how, make in COPIES.items():
        env = CoverageParallelEnv(config=config)
        twin = make(env)
        obs, _ = env.reset(seed=4)
        twin_obs, _ = twin.reset(seed=4)
        assert same(obs, twin_obs), how
        visits = twin.core.last_obs.grid[0, :, 2]  # (k,z,z) visit channel of each window
        assert visits[:, 4, 4].tolist() == [1, 1, 1], how  # each agent's own start cell
        before = env.state().copy()
        env_trace(twin, 30, 0)
        assert np.array_equal(env.state(), before), how
