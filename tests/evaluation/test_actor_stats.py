"""actor_stats (the statistics of `covermarl diagnose`) against evaluate_policy and by hand."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from covermarl.algos.maddpg import MADDPG, MADDPGConfig
from covermarl.buffers.schema import obs_dims
from covermarl.cli import main
from covermarl.cli import policies as P
from covermarl.config_io import to_dict
from covermarl.env.config import EnvConfig
from covermarl.evaluation.actor_stats import actor_stats
from covermarl.evaluation.evaluate import evaluate_policy
from covermarl.models.config import ModelConfig

torch.set_num_threads(1)

TINY = EnvConfig(height=5, width=5, n_static_obstacles=3, n_agents=2, n_dynamic_obstacles=1,
                 max_steps=15, observation="pil", window=3)  # fmt: skip
MODEL = ModelConfig(actor_hidden=(16,), critic_hidden=(16,))


def learner(seed: int = 0) -> MADDPG:
    return MADDPG(obs_dims(TINY), MADDPGConfig(), MODEL, seed=seed)


@pytest.mark.parametrize("greedy", [True, False])
def test_same_episodes_and_actions_as_evaluate(greedy: bool) -> None:
    # 70 episodes: a full batch of 64 and a padded one, as in evaluate_policy
    stats = actor_stats(learner(), TINY, episodes=70, seed=3, greedy=greedy)
    rep = evaluate_policy(learner().policy(greedy=greedy), TINY, 70, seed=3)
    assert stats["coverage_pct"] == pytest.approx(rep["summary"]["coverage_pct"]["mean"])
    assert sum(stats["action_freq"].values()) == pytest.approx(1.0)
    moves = sum(ep["moves"] for ep in rep["episodes"])
    # every alive agent-step either moved, was blocked or chose NoOp
    n = stats["agent_steps"]
    assert moves == pytest.approx(n * (1 - stats["noop_frac"] - stats["blocked_frac"]))
    for key in ("blocked_frac", "near_tie_frac", "repeat_obs_frac", "max_prob", "top_gap"):
        assert 0.0 <= stats[key] <= 1.0, key
    assert 0.0 <= stats["entropy"] <= np.log(5)
    assert 0 <= stats["last_gain_step"] <= TINY.max_steps


def test_a_constant_noop_actor_repeats_its_observation() -> None:
    ln = learner()
    with torch.no_grad():  # only NoOp has a large logit: greedy = always NoOp
        for p in ln.actors.parameters():
            p.zero_()
        bias = [p for name, p in ln.actors.named_parameters() if name.endswith("bias")][-1]
        bias[..., 4] = 10.0
    stats = actor_stats(ln, TINY.replace(n_dynamic_obstacles=0), episodes=4, seed=1)
    assert stats["noop_frac"] == 1.0 and stats["blocked_frac"] == 0.0
    assert stats["max_prob"] > 0.99 and stats["entropy"] < 0.01
    # nothing moves: every observation after the first repeats
    assert stats["repeat_obs_frac"] == pytest.approx(1 - 1 / TINY.max_steps)
    assert stats["last_gain_step"] == 0.0


def test_diagnose_cli_prints_and_writes_json(tmp_path, monkeypatch, capsys) -> None:
    cfg = tmp_path / "env.yaml"
    cfg.write_text(json.dumps({"env": to_dict(TINY)}))
    run = tmp_path / "run"
    run.mkdir()

    def resolve(spec, env_config, seed=0, device="cpu", sample=False):  # type: ignore[no-untyped-def]
        assert spec == str(run)
        return learner().policy(greedy=not sample)

    monkeypatch.setattr(P, "resolve_policy", resolve)
    out = tmp_path / "stats.json"
    code = main(["diagnose", "--policy", str(run), "--config", str(cfg), "--episodes", "5",
                 "--seed", "1", "--json", str(out)])  # fmt: skip
    assert code == 0
    text = capsys.readouterr().out
    assert f"{run}:greedy" in text and f"{run}:sampled" in text
    stats = json.loads(out.read_text())["stats"]
    assert [s["greedy"] for s in stats] == [True, False]
    assert stats[0]["episodes"] == 5 and stats[0]["policy"] == str(run)


def test_diagnose_rejects_a_planner(tmp_path, capsys) -> None:
    cfg = tmp_path / "env.yaml"
    cfg.write_text(json.dumps({"env": to_dict(TINY)}))
    code = main(["diagnose", "--policy", "random", "--config", str(cfg), "--episodes", "2"])
    assert code == 2
    assert "not a MADDPG checkpoint" in capsys.readouterr().err


def test_critic_statistics_leave_the_actions_alone() -> None:
    plain = actor_stats(learner(), TINY, episodes=6, seed=2, greedy=False)
    both = actor_stats(learner(), TINY, episodes=6, seed=2, greedy=False, critic=True)
    assert {k: v for k, v in both.items() if k in plain} == plain
    for key in ("critic_noop_frac", "critic_agree_frac", "q_noop_above_moves_frac"):
        assert 0.0 <= both[key] <= 1.0, key
    assert np.isfinite(both["q_noop_minus_moves"])


def test_diagnose_critic_loads_a_trained_checkpoint(tmp_path, capsys) -> None:
    from covermarl.config_io import load_yaml
    from covermarl.training.config import ExperimentConfig
    from covermarl.training.off_policy import train

    cfg = ExperimentConfig.from_dict({
        "env": to_dict(TINY), "model": {"actor_hidden": [16], "critic_hidden": [16]},
        "replay": {"capacity": 2000, "batch_size": 16},
        "train": {"episodes": 4, "num_envs": 2, "warmup_steps": 20, "updates_per_step": 1,
                  "eval_every": 0, "eval_episodes": 2, "checkpoint_every": 4},
        "eval": {"episodes": 2},
    })  # fmt: skip
    train(cfg, tmp_path / "run", final_eval=False)
    env_file = tmp_path / "env.yaml"
    env_file.write_text(json.dumps({"env": load_yaml(tmp_path / "run" / "config.yaml")["env"]}))
    out = tmp_path / "stats.json"
    code = main(["diagnose", "--policy", str(tmp_path / "run"), "--config", str(env_file),
                 "--episodes", "4", "--critic", "--json", str(out)])  # fmt: skip
    assert code == 0
    assert "critic: noop" in capsys.readouterr().out
    greedy, sampled = json.loads(out.read_text())["stats"]
    # the sampled actions are those of `covermarl evaluate --sample` on the same maps
    pol = P.resolve_policy(str(tmp_path / "run"), TINY, seed=0, sample=True)
    rep = evaluate_policy(pol, TINY, 4, seed=0)
    assert sampled["coverage_pct"] == pytest.approx(rep["summary"]["coverage_pct"]["mean"])
    assert "critic_agree_frac" in greedy
