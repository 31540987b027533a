"""Rollout storage filled from the batched core: compact dtypes, every array equal to what the
core returned, bootstrap values only on truncated steps, the true o_{t+1} at episode ends."""

from __future__ import annotations

import numpy as np
import pytest

from covermarl.buffers.rollout import RolloutBuffer
from covermarl.buffers.schema import obs_dims
from covermarl.env.config import EnvConfig
from covermarl.env.core import CoverageCore
from covermarl.env.types import learner_vector


def small_env() -> EnvConfig:
    # 3x3 with 2 agents and a 10-step limit: some episodes terminate, others are truncated
    return EnvConfig(
        height=3,
        width=3,
        n_static_obstacles=0,
        n_agents=2,
        max_steps=10,
        n_dynamic_obstacles=0,
        window=3,
    )


def test_rollout_holds_what_the_core_returned() -> None:
    env = small_env()
    e, t_len = 64, 25
    core = CoverageCore(env, e)
    obs = core.reset(0)
    buf = RolloutBuffer(
        t_len,
        e,
        env.n_agents,
        core.grid_shape,
        core.vector_dim,
        core.state_shape,
        core.state_vector_dim,
        keep_final_obs=True,
    )
    assert buf.grid.dtype == np.uint8 and buf.state_grid.dtype == np.uint8
    assert buf.action.dtype == np.uint8 and buf.mask.dtype == bool
    rng = np.random.default_rng(0)
    seen, results = [], []
    for _ in range(t_len):
        logits = rng.random(obs.mask.shape) * obs.mask
        actions = logits.argmax(-1)
        boot = np.full((0, env.n_agents), 0.0, dtype=np.float32)
        seen.append((obs.copy(), actions))
        buf.add_step(obs, actions, np.zeros((e, 2), np.float32), np.ones((e, 2), np.float32))
        res = core.step(actions)
        boot = rng.random((res.done_idx.size, env.n_agents)).astype(np.float32)
        results.append((res, boot, res.final_obs.copy(), res.obs.copy()))
        buf.add_result(res, boot)
        obs = res.obs
    assert buf.full
    with pytest.raises(IndexError):
        buf.add_step(obs, actions, np.zeros((e, 2)), np.zeros((e, 2)))
    buf.finish(obs, np.zeros((e, 2), np.float32))
    assert buf.terminated.any() and buf.truncated.any()
    ng, _ = buf.next_local_obs()
    for t, ((o, a), (res, boot, final, nxt)) in enumerate(zip(seen, results, strict=True)):
        np.testing.assert_array_equal(buf.grid[t], o.grid)
        np.testing.assert_array_equal(buf.state_grid[t], o.state_grid)
        np.testing.assert_array_equal(buf.mask[t], o.mask)
        np.testing.assert_array_equal(buf.first[t], o.first)
        np.testing.assert_array_equal(buf.action[t], a)
        np.testing.assert_array_equal(buf.reward[t], res.reward)
        np.testing.assert_array_equal(buf.boot_value[t, res.done_idx], boot)
        not_done = np.setdiff1d(np.arange(e), res.done_idx)
        assert (buf.boot_value[t, not_done] == 0).all()
        # o_{t+1}: the final observation where the episode ended, the next one elsewhere
        expect = nxt.grid.copy()
        expect[res.done_idx] = final.grid
        np.testing.assert_array_equal(ng[t], expect)
        assert not np.array_equal(final.grid, nxt.grid[res.done_idx]) or res.done_idx.size == 0
    buf.clear()
    assert buf.pos == 0 and not buf.final_obs


def test_with_a_coverage_map_the_vector_holds_the_minimap_and_o_next_too() -> None:
    env = small_env().replace(height=5, width=5, coverage_map=3)
    d = obs_dims(env)
    e, t_len, k = 16, 14, env.n_agents
    core = CoverageCore(env, e)
    obs = core.reset(0)
    buf = RolloutBuffer(t_len, e, k, d.grid_shape, d.learner_vector_dim, d.state_shape,
                        d.state_vector_dim, keep_final_obs=True)  # fmt: skip
    assert buf.vector.shape == (t_len, e, k, d.vector_dim + 18)
    rng = np.random.default_rng(1)
    seen, nexts = [], []
    zeros = np.zeros((e, k), np.float32)
    for _ in range(t_len):
        actions = (rng.random(obs.mask.shape) * obs.mask).argmax(-1)
        seen.append(learner_vector(obs).copy())
        buf.add_step(obs, actions, zeros, zeros)
        res = core.step(actions)
        nexts.append(learner_vector(res.next_obs()).copy())
        buf.add_result(res)
        obs = res.obs
    buf.finish(obs, zeros)
    assert buf.truncated.any()
    _, nv = buf.next_local_obs()
    for t in range(t_len):
        np.testing.assert_array_equal(buf.vector[t], seen[t])
        np.testing.assert_array_equal(nv[t], nexts[t])  # the final minimap where one ended


def test_bad_use_raises() -> None:
    with pytest.raises(ValueError, match="length"):
        RolloutBuffer(0, 2, 2, (3, 3, 3), 4, (5, 4, 4), 8)
    buf = RolloutBuffer(2, 1, 1, (3, 3, 3), 4, (5, 4, 4), 5, hidden_size=8)
    core = CoverageCore(EnvConfig(height=4, width=4, n_static_obstacles=0, n_agents=1, window=3), 1)
    obs = core.reset(0)
    with pytest.raises(ValueError, match="hidden"):
        buf.add_step(obs, np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)))
    with pytest.raises(ValueError, match="steps"):
        buf.finish(obs, np.zeros((1, 1)))
    with pytest.raises(ValueError, match="keep_final_obs"):
        buf.next_local_obs()
