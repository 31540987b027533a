"""PettingZoo's own test kit (`pettingzoo.test`), every test that applies to this env.

Settings the kit needs, per test:
- `parallel_seed_test`, `seed_test`, `max_cycles_test`, `state_test` sample actions from
  the action space without the mask, so those envs play masked actions as NoOp
  (`invalid_action="noop"`); the others sample from `action_mask` and keep the default
  (`"raise"`).
- `max_cycles_test` calls `mod.parallel_env(max_cycles=4)` and `mod.env(max_cycles=4)` (AEC):
  `covermarl.parallel_env` / `covermarl.aec_env` on the default 10x10 config, which no team
  covers in 4 steps.
- `render_test` builds the env with every mode of `metadata["render_modes"]`, "human"
  included: without a display (CI) matplotlib's backend is Agg and the window draws
  nothing; render() returns None as the kit requires.
Not run: `test_save_obs` (saves image observations; ours are a Dict);
`manual_control_test` / `performance_benchmark` (a keyboard loop and a timing printout, not
checks); `bombardment_test`, api_test's random play loop repeated, which in pettingzoo 1.28
fails on every Dict observation with an "observation" key (its `test_observation` compares
the inner array with the outer dict: AttributeError 'dict' object has no attribute 'shape').
"""

from __future__ import annotations

import functools
import types
import warnings
from typing import Any

import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
    state_test,
)
from test_pettingzoo import CONFIGS

import covermarl


@pytest.mark.parametrize("fields", CONFIGS)
def test_parallel_api_test(fields: dict[str, Any]) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the kit warns about missing/extra keys
        parallel_api_test(covermarl.parallel_env(**fields), num_cycles=60)


@pytest.mark.parametrize("fields", CONFIGS)
def test_api_test_aec(fields: dict[str, Any]) -> None:
    api_test(covermarl.aec_env(**fields), num_cycles=60)


@pytest.mark.parametrize("fields", [CONFIGS[0], CONFIGS[2]])
def test_parallel_seed_test(fields: dict[str, Any]) -> None:
    parallel_seed_test(
        functools.partial(covermarl.parallel_env, **fields, invalid_action="noop"), num_cycles=50
    )


def test_seed_test_aec() -> None:
    seed_test(
        functools.partial(covermarl.aec_env, **CONFIGS[2], invalid_action="noop"), num_cycles=50
    )


def test_max_cycles_test() -> None:
    mod = types.SimpleNamespace(
        parallel_env=functools.partial(covermarl.parallel_env, invalid_action="noop"),
        env=functools.partial(covermarl.aec_env, invalid_action="noop"),
    )
    max_cycles_test(mod)


@pytest.mark.parametrize("fields", [CONFIGS[2], CONFIGS[3]])
def test_render_test(fields: dict[str, Any]) -> None:
    render_test(functools.partial(covermarl.aec_env, **fields))


@pytest.mark.parametrize("fields", CONFIGS)
def test_state_test(fields: dict[str, Any]) -> None:
    state_test(
        covermarl.aec_env(**fields, invalid_action="noop"),
        covermarl.parallel_env(**fields, invalid_action="noop"),
        num_cycles=30,
    )
