"""Extra reward terms (`EnvConfig.extra_rewards`): the core against literal code, the
paper's terms untouched, config errors, and every reader of `reward_terms`."""

from __future__ import annotations

import numpy as np
import pytest

from covermarl.config_io import ConfigError
from covermarl.env import rewards as R
from covermarl.env.config import EnvConfig
from covermarl.env.core import CoverageCore
from covermarl.env.pettingzoo import INFO_KEYS, CoverageParallelEnv, info_keys
from covermarl.env.types import REWARD_TERMS
from covermarl.policy import random_allowed_actions

BASE = {
    "height": 6,
    "width": 6,
    "n_agents": 3,
    "n_static_obstacles": 4,
    "n_dynamic_obstacles": 2,
    "max_steps": 30,
    "battery_capacity": 2.0,
    "lambda1": 0.3,
    "idle_drain": 0.5,
}
EXTRA = {"extra_rewards": ("team_cover",), "extra_reward_coefs": (0.75,)}


def literal_team_cover(before_visits, after_visits, alive_before, running, coef):
    """One env, loops: every agent that acted gets coef x the cells whose V_tot went 0 -> >= 1."""
    rows, cols = len(before_visits), len(before_visits[0])
    gained = 0
    for r in range(rows):
        for c in range(cols):
            if before_visits[r][c] == 0 and after_visits[r][c] > 0:
                gained += 1
    return [coef * gained if (running and alive) else 0.0 for alive in alive_before]


def test_team_cover_equals_literal_code_and_leaves_the_paper_terms_alone() -> None:
    plain = CoverageCore(EnvConfig(**BASE), num_envs=5, autoreset=False)
    extra = CoverageCore(EnvConfig(**BASE, **EXTRA), num_envs=5, autoreset=False)
    assert extra.reward_terms == (*REWARD_TERMS, "team_cover")
    assert plain.reward_terms == REWARD_TERMS
    obs = plain.reset(11)
    np.testing.assert_array_equal(extra.reset(11).state_grid, obs.state_grid)
    rng = np.random.default_rng(3)
    seen_gain = seen_zero_for_inactive = False
    for _ in range(BASE["max_steps"]):
        before = extra.world.copy()
        actions = random_allowed_actions(obs.mask, rng)
        res, res_x = plain.step(actions), extra.step(actions)
        obs = res.obs
        # the paper's terms, the reward table and every outcome are untouched
        np.testing.assert_array_equal(res_x.reward_terms[..., :4], res.reward_terms)
        np.testing.assert_array_equal(res_x.moved, res.moved)
        np.testing.assert_array_equal(res_x.obs.grid, res.obs.grid)
        np.testing.assert_array_equal(extra.world.agent_pos, plain.world.agent_pos)
        assert res_x.reward_terms.shape == (5, 3, 5) and res_x.reward_terms.dtype == np.float32
        np.testing.assert_array_equal(res_x.reward, res.reward + res_x.reward_terms[..., 4])
        after = extra.world
        for e in range(5):
            want = literal_team_cover(
                before.visits[e].tolist(),
                after.visits[e].tolist(),
                before.alive[e].tolist(),
                not before.done[e],
                0.75,
            )
            np.testing.assert_allclose(res_x.reward_terms[e, :, 4], want, rtol=0, atol=1e-6)
            seen_gain |= max(want) > 0
            seen_zero_for_inactive |= (not before.done[e]) and not all(before.alive[e])
        if after.done.all():
            break
    assert seen_gain and seen_zero_for_inactive  # both branches of the rule were exercised


def test_no_extra_term_keeps_the_four_term_shape() -> None:
    core = CoverageCore(EnvConfig(**BASE), num_envs=2)
    obs = core.reset(0)
    res = core.step(random_allowed_actions(obs.mask, np.random.default_rng(0)))
    assert res.reward_terms.shape == (2, 3, 4)
    assert R.reward_term_names(core.config) == REWARD_TERMS


@pytest.mark.parametrize(
    ("fields", "match"),
    [
        ({"extra_rewards": ("frontier",), "extra_reward_coefs": (1.0,)}, r"extra_rewards\[0\]"),
        ({"extra_rewards": ("team_cover",)}, r"extra_reward_coefs has 0 values for 1"),
        ({"extra_rewards": ("team_cover",), "extra_reward_coefs": (-1.0,)}, r"must be >= 0"),
        ({"extra_rewards": ("team_cover",), "extra_reward_coefs": (np.nan,)}, r"finite"),
        (
            {"extra_rewards": ("team_cover", "team_cover"), "extra_reward_coefs": (1.0, 1.0)},
            r"names a term twice",
        ),
    ],
)
def test_bad_extra_reward_configs_are_refused(fields: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        EnvConfig(**fields)


def test_yaml_names_the_terms() -> None:
    cfg = EnvConfig.from_dict({"extra_rewards": ["team_cover"], "extra_reward_coefs": [2]})
    assert cfg.extra_rewards == ("team_cover",) and cfg.extra_reward_coefs == (2.0,)


def test_pettingzoo_infos_carry_the_extra_terms() -> None:
    cfg = EnvConfig(**BASE, **EXTRA)
    env = CoverageParallelEnv(config=cfg)
    _, infos = env.reset(seed=4)
    keys = info_keys(cfg)
    assert keys == (*INFO_KEYS[:4], "reward_team_cover", *INFO_KEYS[4:])
    assert all(list(info) == list(keys) for info in infos.values())
    assert info_keys(EnvConfig(**BASE)) == INFO_KEYS
    rng = np.random.default_rng(0)
    for _ in range(5):
        acts = {}
        for ag, o in env._agent_obs(env.agents).items():
            acts[ag] = int(rng.choice(np.flatnonzero(o["action_mask"])))
        _, rewards, _, _, infos = env.step(acts)
        for ag, info in infos.items():
            parts = [info[k] for k in keys[:5]]
            assert list(info) == list(keys)
            assert rewards[ag] == pytest.approx(sum(parts), abs=1e-5)


def test_step_cost_charges_every_acting_agent_until_the_episode_ends() -> None:
    """Literal rule: -coef for each agent whose battery was not empty before the step, in
    every env still running before it; 0 once the env is done or the agent is depleted."""
    fields = {"extra_rewards": ("team_cover", "step_cost"), "extra_reward_coefs": (0.75, 2.0)}
    core = CoverageCore(EnvConfig(**BASE, **fields), num_envs=4, autoreset=False)
    assert core.reward_terms == (*REWARD_TERMS, "team_cover", "step_cost")
    obs = core.reset(5)
    rng = np.random.default_rng(1)
    seen_cost = seen_done_zero = seen_depleted_zero = False
    for _ in range(BASE["max_steps"] + 2):  # runs past the horizon: frozen envs pay nothing
        before = core.world.copy()
        res = core.step(random_allowed_actions(obs.mask, rng))
        obs = res.obs
        for e in range(4):
            for i in range(3):
                acted = (not before.done[e]) and bool(before.alive[e, i])
                assert res.reward_terms[e, i, 5] == (-2.0 if acted else 0.0)
                seen_cost |= acted
                seen_done_zero |= bool(before.done[e])
                seen_depleted_zero |= (not before.done[e]) and not before.alive[e, i]
        np.testing.assert_allclose(res.reward, res.reward_terms.sum(-1), atol=1e-5)
    assert seen_cost and seen_done_zero and seen_depleted_zero
