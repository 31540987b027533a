"""The env fuzz (`covermarl bench fuzz`) in CI: a few seconds of random configs x masked
random steps find no violation, and the checker does catch planted ones."""

from __future__ import annotations

import numpy as np
import pytest

from covermarl.env import CoverageCore, EnvConfig
from covermarl.env.fuzz import FuzzReport, check_observation, fuzz, run_config


def test_random_configs_break_no_invariant() -> None:
    report = fuzz(configs=25, seed=1, steps=60, num_envs=3)
    assert report.violations == []
    assert report.configs == 25 and report.env_steps == 25 * 60 * 3
    assert report.episodes_ended > 100  # many auto-resets were checked too
    for feature in ("pil", "etr", "battery", "dynamic", "fixed_starts", "warehouse", "noop"):
        assert report.features[feature] > 0, feature


def test_same_seed_same_fuzz() -> None:
    a, b = fuzz(configs=3, seed=5), fuzz(configs=3, seed=5)
    assert (a.env_steps, a.episodes_ended) == (b.env_steps, b.episodes_ended)


def planted_core(cfg: EnvConfig) -> CoverageCore:
    core = CoverageCore(cfg, 2)
    core.reset(0)
    return core


def test_checker_catches_a_wrong_mask_and_a_static_agent() -> None:
    cfg = EnvConfig(height=5, width=5, n_static_obstacles=4, n_agents=2)
    core = planted_core(cfg)
    obs = core.observe()
    assert check_observation(cfg, core.world, obs, "ok") == []
    bad = obs.copy()
    bad.mask[1, 0, :4] = ~bad.mask[1, 0, :4]
    assert any("env 1: mask" in v for v in check_observation(cfg, core.world, bad, "x"))
    world = core.world.copy()
    r, c = np.argwhere(world.static[0])[0]
    world.agent_pos[0, 1] = (r, c)
    found = check_observation(cfg, world, obs, "x")
    assert any("on a static cell" in v for v in found)


def test_checker_catches_a_batched_env_that_differs(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = EnvConfig(height=5, width=5, n_static_obstacles=3, n_agents=2, max_steps=8)
    real_step = CoverageCore.step

    def step(self: CoverageCore, actions: np.ndarray):  # type: ignore[no-untyped-def]
        out = real_step(self, actions)
        if self.num_envs > 1:  # a batch-only bug: env 1's visits drift
            self.world.visits[1] += 1
        return out

    monkeypatch.setattr(CoverageCore, "step", step)
    report = FuzzReport()
    run_config(cfg, 0, 5, 2, report, singles=True)
    assert any("differs from the single env" in v for v in report.violations)


def test_bench_fuzz_command(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from covermarl.cli import main

    assert main(["bench", "fuzz", "--seconds", "0.5", "--steps", "10", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["violations"] == 0 and out["configs"] >= 1 and out["env_steps"] > 0
