"""On-policy run configs: every shipped MAPPO/IPPO YAML loads with nothing dropped; bad keys
and budgets raise; a tiny run writes its summary with held-out greedy and sampled figures."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from covermarl.config_io import ConfigError, configs_dir, load_yaml, to_dict
from covermarl.training.on_policy import load_run_config, main

ON_POLICY = [
    p
    for p in sorted(configs_dir().rglob("*.yaml"))
    if load_yaml(p).get("algo", {}).get("name") in ("mappo", "ippo")
]


def test_the_four_paper_cells_ship_a_mappo_config() -> None:
    names = {p.name for p in ON_POLICY}
    for cell in ("10x10_w3", "10x10_w9", "20x20_w5", "20x20_w17"):
        assert f"mappo_etr_{cell}.yaml" in names


@pytest.mark.parametrize("path", ON_POLICY, ids=lambda p: p.stem)
def test_every_on_policy_yaml_loads_with_nothing_dropped(path: Path) -> None:
    cfg = load_run_config(path)
    resolved = to_dict(cfg)
    for section, values in load_yaml(path).items():
        for key, value in values.items():
            assert resolved[section][key] == value, (section, key)
    small = cfg.env.height == 10
    assert cfg.env.n_agents == (3 if small else 5)
    assert cfg.env.max_steps == (90 if small else 140)
    assert cfg.env.observation == "etr"
    assert (cfg.eval.episodes, cfg.eval.seed) == (100, 1)
    assert cfg.train.eval_seed != cfg.eval.seed  # progress checks never see the final maps


def test_bad_run_configs_raise() -> None:
    with pytest.raises(ConfigError, match="unknown key"):
        load_run_config(None, ["algo.nope=1"])
    with pytest.raises(ConfigError, match=r"train\.max_cpu_minutes"):
        load_run_config(None, ["train.max_cpu_minutes=0"])
    with pytest.raises(ConfigError, match=r"algo\.name"):
        load_run_config(None, ["algo.name=qmix"])


def test_a_tiny_run_writes_its_summary(tmp_path: Path) -> None:
    sets = [
        "env.height=5",
        "env.width=5",
        "env.n_static_obstacles=2",
        "env.n_agents=2",
        "env.max_steps=12",
        "env.window=3",
        "env.n_dynamic_obstacles=0",
        "algo.num_envs=8",
        "algo.rollout_length=8",
        "algo.total_env_steps=128",
        "algo.minibatches=2",
        "algo.hidden=16",
        "algo.critic_hidden=16",
        "train.eval_every=1",
        "train.eval_episodes=4",
        "eval.episodes=6",
    ]
    out = tmp_path / "run"
    args = [
        "--config",
        str(configs_dir() / "paper" / "mappo_etr_10x10_w9.yaml"),
        "--out",
        str(out),
        "--summary",
        str(tmp_path / "s.json"),
        "--no-progress",
    ]
    for item in sets:
        args += ["--set", item]
    assert main(args) == 0
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["updates"] == 2 and summary["env_steps"] == 128
    for mode in ("greedy", "sampled"):
        cov = summary[mode]["coverage_pct"]
        assert 0 <= cov["mean"] <= 100 and cov["n"] == 6
    assert (out / "updates.csv").is_file() and (out / "eval.csv").is_file()
    assert (out / "last.pt").is_file()
    assert summary["train_cpu_seconds"] > 0
