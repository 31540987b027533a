"""The learner registry and protocol: names, config classes, building from a config."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from covermarl.algos import DEFAULT_LEARNER, LEARNERS, algo_config_class, learner_class
from covermarl.algos.base import Learner, OffPolicyLearner
from covermarl.algos.maddpg import MADDPG, MADDPGConfig
from covermarl.config_io import ConfigError
from covermarl.env.core import CoverageCore
from covermarl.training.config import ExperimentConfig

torch.set_num_threads(1)

SMALL = {
    "env": {"height": 4, "width": 4, "n_static_obstacles": 0, "n_agents": 2,
            "n_dynamic_obstacles": 0, "max_steps": 8, "window": 3},
    "model": {"actor_hidden": [8], "critic_hidden": [8]},
    "replay": {"capacity": 64, "batch_size": 4},
    "train": {"num_envs": 2, "warmup_steps": 4},
}  # fmt: skip


def test_registry_maps_names_to_learners_with_their_config_class() -> None:
    assert LEARNERS["maddpg"] is MADDPG and DEFAULT_LEARNER == "maddpg"
    for name, cls in LEARNERS.items():
        assert cls.name == name
        # one config class may serve several names (mappo / ippo): `name` picks the variant
        assert algo_config_class(name)(name=name).name == name  # type: ignore[call-arg]
    with pytest.raises(ConfigError, match=r"'nope' is not a learner; known: .*'maddpg'"):
        learner_class("nope")


def test_maddpg_is_an_off_policy_learner_built_from_a_config() -> None:
    cfg = ExperimentConfig.from_dict(SMALL)
    learner = MADDPG.from_config(cfg)
    assert isinstance(learner, Learner) and isinstance(learner, OffPolicyLearner)
    assert not learner.on_policy and not learner.recurrent
    core = CoverageCore(cfg.env, num_envs=3)
    obs = core.reset([0, 2, 4])
    assert learner.dims.grid_shape == core.grid_shape
    assert learner.dims.state_shape == core.state_shape
    actions, hidden, extras = learner.act(obs, learner.initial_hidden(3))
    assert actions.shape == (3, 2) and hidden is None and extras == {}
    assert np.take_along_axis(obs.mask, actions[..., None], axis=-1).all()
    # warm-up: random allowed actions from the loop's generator, actors afterwards
    rng = np.random.default_rng(0)
    warm, _ = learner.explore(obs, None, env_steps=0, rng=rng)
    assert np.take_along_axis(obs.mask, warm[..., None], axis=-1).all()
    assert rng.bit_generator.state != np.random.default_rng(0).bit_generator.state
    rng2 = np.random.default_rng(0)
    learner.explore(obs, None, env_steps=4, rng=rng2)
    assert rng2.bit_generator.state == np.random.default_rng(0).bit_generator.state


def test_an_evaluation_policy_loads_without_critics_or_optimizers() -> None:
    cfg = ExperimentConfig.from_dict(SMALL)
    trained = MADDPG.from_config(cfg)
    actors_only = {"actors": trained.state_dict()["actors"]}
    fresh = MADDPG.from_config(cfg.replace(train=cfg.train.__class__(seed=5, num_envs=2)))
    fresh.load_state_dict(actors_only, actors_only=True)
    core = CoverageCore(cfg.env, num_envs=2)
    obs = core.reset([0, 2])
    a = trained.policy(greedy=True).act(obs, core.world)
    b = fresh.policy(greedy=True).act(obs, core.world)
    assert np.array_equal(a, b)


def test_config_name_selects_the_config_class() -> None:
    assert isinstance(ExperimentConfig.from_dict({}).algo, MADDPGConfig)
    named = ExperimentConfig.from_dict({"algo": {"name": "maddpg", "gamma": 0.9}})
    assert named.algo == MADDPGConfig(gamma=0.9)
    assert named.to_dict()["algo"]["name"] == "maddpg"
    with pytest.raises(ConfigError, match="is not a learner"):
        ExperimentConfig.from_dict({"algo": {"name": "mappo_typo"}})
    with pytest.raises(ConfigError, match="unknown key"):
        ExperimentConfig.from_dict({"algo": {"name": "maddpg", "clip_eps": 0.2}})
