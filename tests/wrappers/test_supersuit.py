"""Issue 16's recipe: SuperSuit's `concat_vec_envs_v1` cloudpickles the env, even with
num_cpus=0; the copies must play the same game as envs built directly (before the copy fix
their visit channels read all zeros). Skipped without supersuit (in `dev`)."""

from __future__ import annotations

import numpy as np
import pytest

ss = pytest.importorskip("supersuit", reason="needs supersuit (in the dev extra)")

import covermarl  # noqa: E402  (after the skip)


def test_concatenated_copies_play_like_fresh_envs() -> None:
    vec = ss.concat_vec_envs_v1(
        ss.pettingzoo_env_to_vec_env_v1(covermarl.parallel_env("paper-10x10")),
        2,
        num_cpus=0,
        base_class="gymnasium",
    )
    obs, _ = vec.reset(seed=5)  # env i is reset with seed 5 + i
    direct = [covermarl.parallel_env("paper-10x10") for _ in range(2)]
    ref = [env.reset(seed=5 + i)[0] for i, env in enumerate(direct)]
    rng = np.random.default_rng(0)
    for _ in range(30):
        for j in range(6):
            e, a = divmod(j, 3)
            assert np.array_equal(obs["observation"][j], ref[e][f"agent_{a}"]["observation"])
            assert np.array_equal(obs["action_mask"][j], ref[e][f"agent_{a}"]["action_mask"])
        masks = obs["action_mask"].astype(bool)
        actions = (rng.random(masks.shape) * masks).argmax(-1)
        obs, rewards, _, _, _ = vec.step(actions)
        for e, env in enumerate(direct):
            out = env.step({f"agent_{a}": int(actions[3 * e + a]) for a in range(3)})
            ref[e] = out[0]
            assert np.allclose(rewards[3 * e : 3 * e + 3], [out[1][f"agent_{a}"] for a in range(3)])
