"""`covermarl train` on a MAPPO config: the on-policy loop writes the MADDPG kind of run
folder, `--resume` continues it, and `evaluate` / `render` load its checkpoints (actors only)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from covermarl.cli import main
from covermarl.config_io import configs_dir
from covermarl.training.checkpoint import load_policy, read_checkpoint

MAPPO = configs_dir() / "paper" / "mappo_etr_10x10_w9.yaml"
SIX = [
    "env.height=6",
    "env.width=6",
    "env.n_static_obstacles=4",
    "env.n_agents=2",
    "env.max_steps=20",
    "env.window=3",
    "env.n_dynamic_obstacles=0",
    "algo.num_envs=16",
    "algo.rollout_length=16",
    "algo.minibatches=2",
    "algo.hidden=32",
    "algo.critic_hidden=32",
    "train.eval_every=20",
    "train.eval_episodes=8",
    "train.checkpoint_every=20",
    "train.max_cpu_minutes=null",
    "train.max_minutes=null",
    "eval.episodes=10",
]


def _sets(items: list[str]) -> list[str]:
    out: list[str] = []
    for item in items:
        out += ["--set", item]
    return out


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mappo") / "run"
    # --episodes 64 = 64 x 20 = 1280 env steps = 5 rollouts of 16 envs x 16 steps
    argv = ["train", "--config", str(MAPPO), "--episodes", "64", "--out", str(out)]
    assert main([*argv, "--no-progress", *_sets(SIX)]) == 0
    return out


def test_train_writes_the_run_folder(run_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for name in ("config.yaml", "episodes.csv", "updates.csv", "eval.csv", "last.pt",
                 "best.pt", "curves.png", "final_eval.json", "summary.json"):  # fmt: skip
        assert (run_dir / name).is_file(), name
    assert any((run_dir / "tb").iterdir())
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["updates"] == 5 and summary["env_steps"] == 1280
    assert summary["greedy"]["coverage_pct"]["n"] == 10
    final = json.loads((run_dir / "final_eval.json").read_text())
    assert final["summary"]["coverage_pct"]["n"] == 10
    ck = read_checkpoint(run_dir / "best.pt")
    assert ck["learner_name"] == "mappo"
    # an existing run is not overwritten
    argv = ["train", "--config", str(MAPPO), "--out", str(run_dir), "--no-progress"]
    assert main([*argv, *_sets(SIX)]) == 2
    capsys.readouterr()


def test_resume_continues_an_on_policy_run(run_dir: Path, tmp_path: Path) -> None:
    import shutil

    out = tmp_path / "more"
    shutil.copytree(run_dir, out)
    # more episodes on resume: the schedule is env steps, so the config must still match
    argv = ["train", "--resume", str(out), "--no-progress", "--no-final-eval"]
    assert main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["updates"] == 5  # already finished: nothing more to do, nothing lost


def test_evaluate_and_render_load_a_ppo_checkpoint(
    run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    policy, env = load_policy(run_dir)
    assert policy.name.startswith("mappo:") and env.height == 6
    report = tmp_path / "eval.json"
    cfg = str(run_dir / "config.yaml")
    for extra in ([], ["--sample"]):
        argv = ["evaluate", "--policy", str(run_dir), "--policy", "random", "--config", cfg]
        rc = main([*argv, "--episodes", "6", "--seed", "1", "--json", str(report),
                   "--no-progress", *extra])  # fmt: skip
        assert rc == 0
        assert report.is_file()
    gif = tmp_path / "ep.gif"
    argv = ["render", "--policy", str(run_dir / "last.pt"), "--config", cfg, "--out", str(gif)]
    assert main(argv) == 0 and gif.stat().st_size > 0
    capsys.readouterr()
