"""`covermarl bench train` and `covermarl demo` on tiny settings (seconds)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
import yaml

from covermarl.cli import main
from covermarl.training.bench import bench_train
from covermarl.training.config import ExperimentConfig

torch.set_num_threads(1)

TINY = {
    "env": {"height": 4, "width": 4, "n_static_obstacles": 0, "n_agents": 2,
            "n_dynamic_obstacles": 0, "max_steps": 8, "observation": "pil", "window": 3},
    "model": {"actor_hidden": [16], "critic_hidden": [16]},
    "replay": {"capacity": 2000, "batch_size": 16},
    "train": {"episodes": 8, "num_envs": 2, "warmup_steps": 20, "updates_per_step": 1,
              "eval_every": 4, "eval_episodes": 2, "checkpoint_every": 4},
    "eval": {"episodes": 4},
}  # fmt: skip


def test_bench_train_reports_both_variants() -> None:
    res = bench_train(ExperimentConfig.from_dict(TINY), updates=3, steps=3)
    assert set(res["variants"]) == {"per_agent", "shared"}
    for v in res["variants"].values():
        assert v["env_steps_per_s"] > 0 and v["updates_per_s"] > 0
        # the estimate is the closed form of the measured rates
        total = 8 * 8
        assert v["est_train_s"] == pytest.approx(
            total / v["env_steps_per_s"] + v["schedule_updates"] / v["updates_per_s"]
        )


def test_bench_train_cli_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump(TINY))
    assert main(["bench", "train", "--config", str(cfg), "--updates", "2", "--steps", "2",
                 "--json"]) == 0  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    for name in ("per_agent", "shared"):
        assert {"env_steps_per_s", "updates_per_s"} <= set(out["variants"][name])


TINY_PPO = {
    "env": TINY["env"],
    "algo": {"name": "mappo", "num_envs": 8, "rollout_length": 8, "total_env_steps": 640,
             "minibatches": 2, "hidden": 16, "critic_hidden": 16},
    "train": {"torch_threads": 1},
}  # fmt: skip


def test_bench_train_compares_an_on_policy_and_an_off_policy_config(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ppo, maddpg = tmp_path / "ppo.yaml", tmp_path / "maddpg.yaml"
    ppo.write_text(yaml.safe_dump(TINY_PPO))
    maddpg.write_text(yaml.safe_dump(TINY))
    argv = ["bench", "train", "--config", str(ppo), "--config", str(maddpg), "--rollouts", "2",
            "--updates", "2", "--steps", "2", "--json"]  # fmt: skip
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    first, second = out["configs"]
    assert (first["learner"], first["on_policy"], first["env_steps"]) == ("mappo", True, 128)
    assert (second["learner"], second["on_policy"]) == ("maddpg", False)
    for row in (first, second):
        # end to end includes the updates, so it is never faster than collection alone
        assert 0 < row["train_env_steps_per_s"] <= row["collect_env_steps_per_s"]
    assert out["ratios"]["train_env_steps_per_s"] == pytest.approx(
        first["train_env_steps_per_s"] / second["train_env_steps_per_s"]
    )
    # one on-policy config alone reports its own figures
    assert main(["bench", "train", "--config", str(ppo), "--rollouts", "1"]) == 0
    assert "training end to end" in capsys.readouterr().out


def test_bench_train_stages_and_naive_reference(tmp_path: Path) -> None:
    naive = tmp_path / "naive.py"
    naive.write_text("import sys\nassert len(sys.argv) == 6\nprint('0.5')\n")
    res = bench_train(ExperimentConfig.from_dict(TINY), updates=2, steps=2,
                      variants=("per_agent",), stages=True, naive=str(naive))  # fmt: skip
    assert set(res["variants"]) == {"per_agent"}
    v = res["variants"]["per_agent"]
    assert v["naive_runs_s"] == [0.5, 0.5]
    assert v["naive_ratio"] == pytest.approx(0.5 / v["update_s"])
    stages = v["stages_ms"]
    for name in ("sample", "gather", "targets", "critic_backward", "actor_step", "priorities"):
        assert stages[name] >= 0.0, name
    # the stages cover the update: their sum is about the time of one update
    assert sum(stages.values()) == pytest.approx(1e3 * v["update_s"], rel=1.0)
    with pytest.raises(ValueError, match="unknown variant"):
        bench_train(ExperimentConfig.from_dict(TINY), 1, 1, variants=("both",))


def test_demo_trains_evaluates_and_draws(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump(TINY))
    out = tmp_path / "demo"
    rc = main(["demo", "--config", str(cfg), "--out", str(out), "--episodes", "8",
               "--eval-episodes", "4", "--no-progress"])  # fmt: skip
    assert rc == 0
    for name in ("curves.png", "coverage_curves.png", "heatmap.png", "episode.gif",
                 "demo_summary.json", "best.pt"):  # fmt: skip
        assert (out / name).is_file(), name
    summary = json.loads((out / "demo_summary.json").read_text())
    assert set(summary["coverage_pct"]) == {"learned (MADDPG)", "random", "greedy"}
    assert "greedy" in capsys.readouterr().out
    # re-runnable: a second call evaluates again without retraining
    assert main(["demo", "--config", str(cfg), "--out", str(out), "--episodes", "8",
                 "--eval-episodes", "4", "--no-progress"]) == 0  # fmt: skip
