"""`covermarl bench env` runs end to end on a tiny budget and reports its keys."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from covermarl.env import bench
from covermarl.env.config import load_env_preset


def test_bench_env_json(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    args = parser.parse_args(
        ["--preset", "paper-10x10", "--observation", "pil", "--window", "5", "--num-envs", "4",
         "--steps", "3", "--pz-steps", "5", "--repeats", "3", "--json"]
    )  # fmt: skip
    assert bench.run(args) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("agent_steps_per_s", "pettingzoo_agent_steps_per_s", "speedup"):
        assert out[key] > 0
    assert out["speedup"] == pytest.approx(
        out["agent_steps_per_s"] / out["pettingzoo_agent_steps_per_s"]
    )
    assert (out["window"], out["observation"], out["num_envs"]) == (5, "pil", 4)
    # the reported rate is the median of the three repeats
    assert out["agent_steps_per_s_min"] <= out["agent_steps_per_s"] <= out["agent_steps_per_s_max"]
    assert out["repeats"] == 3


def test_bench_env_rejects_zero_repeats(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    with pytest.raises(SystemExit) as info:  # an argparse usage error, before any work
        parser.parse_args(["--repeats", "0"])
    assert info.value.code == 2
    assert "argument --repeats: must be >= 1, got 0" in capsys.readouterr().err


def test_random_allowed_actions_respect_the_mask() -> None:
    rng = np.random.default_rng(0)
    mask = rng.random((50, 3, 5)) < 0.3
    mask[..., 4] = True
    actions = bench.random_allowed(mask, rng)
    assert np.take_along_axis(mask, actions[..., None], axis=-1).all()
    assert len(np.unique(actions)) == 5  # every action does get drawn


def test_stage_times_cover_the_step() -> None:
    cfg = load_env_preset("paper-10x10").replace(n_agents=2, max_steps=6)
    stages = bench.stage_times(cfg, num_envs=8, steps=14, seed=0)  # two auto-resets
    parts = [v for k, v in stages.items() if k != "step"]
    assert set(stages) >= {"observe_windows", "observe_state_grid", "auto_resets", "rest_of_step"}
    assert all(v >= 0 for v in parts)
    assert stages["auto_resets"] > 0
    # the stages and the rest add up to the step (nested parts are not counted twice)
    assert sum(parts) == pytest.approx(stages["step"], rel=1e-9)


def test_bench_env_stages_flag(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    args = parser.parse_args(
        ["--num-envs", "4", "--steps", "3", "--pz-steps", "3", "--repeats", "1", "--stages",
         "--json"]
    )  # fmt: skip
    assert bench.run(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["stage_us_per_step"]["step"] > 0


def test_bench_env_set_overrides(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    argv = ["--num-envs", "2", "--steps", "2", "--pz-steps", "2", "--repeats", "1", "--json"]
    assert bench.run(parser.parse_args([*argv, "--set", "comm_range=1", "--set", "height=12"])) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["overrides"] == ["comm_range=1", "height=12"] and out["grid"] == [12, 10]
    with pytest.raises(ValueError, match="EnvConfig field"):
        bench.run(parser.parse_args([*argv, "--set", "no_such_field=1"]))
