"""The RLlib MultiAgentEnv: RLlib's env check, then one PPO iteration (a few hundred env
steps) with RLlib's action-masking module, with and without the `coverage_map` minimap
(inside `"observations"`; the layout itself is tested without ray in test_layouts.py).
Skipped without the `rllib` extra, which is not in `dev`: ray[rllib] pins gymnasium
(==1.2.2 for ray 2.61) and brings pyarrow and pandas."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip(
    "ray.rllib",
    reason="needs the rllib extra (pip install '.[rllib]'; not in dev: it pins gymnasium)",
)

from covermarl.wrappers.rllib_env import (
    ENV_NAME,
    CoverageMultiAgentEnv,
    register_rllib_env,
)

pytestmark = pytest.mark.ray

FIELDS = {"height": 5, "width": 5, "n_static_obstacles": 3, "n_agents": 2, "max_steps": 20}


@pytest.mark.parametrize("g", [0, 3])
def test_multi_agent_env_api(g: int) -> None:
    from ray.rllib.utils.pre_checks.env import check_multiagent_environments

    fields = {**FIELDS, "coverage_map": g}
    # RLlib's check steps unmasked random actions: played as NoOp here
    check_multiagent_environments(CoverageMultiAgentEnv({**fields, "invalid_action": "noop"}))
    env = CoverageMultiAgentEnv(fields)
    obs, infos = env.reset(seed=0)
    assert set(obs) == {"agent_0", "agent_1"} and set(infos) == set(obs)
    space = env.observation_spaces["agent_0"]
    assert space.contains(obs["agent_0"])
    assert space["observations"].shape == (3 * 5 * 5 + 4 + 2 * g * g,)
    rng = np.random.default_rng(0)
    for _ in range(20):
        actions = {a: int(rng.choice(np.flatnonzero(o["action_mask"]))) for a, o in obs.items()}
        obs, _, term, trunc, _ = env.step(actions)
        if term["__all__"] or trunc["__all__"]:
            break
    assert term["__all__"] or trunc["__all__"]  # within max_steps
    preset = CoverageMultiAgentEnv({"preset": "paper-10x10", "window": 5})
    assert preset.par_env.config.window == 5 and preset.par_env.config.n_agents == 3


@pytest.mark.parametrize("g", [0, 3])
def test_ppo_iteration_with_the_action_masking_module(g: int) -> None:
    import ray
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.rllib.examples.rl_modules.classes.action_masking_rlm import (
        ActionMaskingTorchRLModule,
    )

    name = register_rllib_env()
    assert name == ENV_NAME
    ray.init(num_cpus=1, include_dashboard=False, ignore_reinit_error=True)
    try:
        config = (
            PPOConfig()
            # masked actions raise (invalid_action="raise"): the module must respect the
            # masks; the env check (random unmasked actions) ran in the test above
            .environment(name, env_config={**FIELDS, "coverage_map": g}, disable_env_checking=True)
            .env_runners(num_env_runners=0)
            .learners(num_learners=0)
            .training(train_batch_size=200, minibatch_size=50, num_epochs=1)
            .multi_agent(policies={"shared"}, policy_mapping_fn=lambda *a, **k: "shared")
            .rl_module(
                rl_module_spec=MultiRLModuleSpec(
                    rl_module_specs={
                        "shared": RLModuleSpec(
                            module_class=ActionMaskingTorchRLModule,
                            model_config={"fcnet_hiddens": [32], "head_fcnet_hiddens": [32]},
                        )
                    }
                )
            )
        )
        algo = config.build_algo()
        result = algo.train()
        algo.stop()
    finally:
        ray.shutdown()
    steps = result["env_runners"]["num_env_steps_sampled_lifetime"]
    assert steps >= 200
