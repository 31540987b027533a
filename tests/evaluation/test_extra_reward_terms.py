"""Evaluation reports with an extra reward term switched on."""

from __future__ import annotations

import pytest

from covermarl.env.config import EnvConfig
from covermarl.evaluation.evaluate import evaluate_policy, validate_report
from covermarl.planners.random import RandomPlanner

CFG = EnvConfig(
    height=5,
    width=5,
    n_agents=2,
    n_static_obstacles=2,
    max_steps=15,
    extra_rewards=("team_cover",),
    extra_reward_coefs=(0.5,),
)


def test_report_has_the_extra_term_return_and_stays_valid() -> None:
    report = evaluate_policy(RandomPlanner(CFG, seed=0), CFG, episodes=4, keep_episodes=True)
    validate_report(report)
    assert "return_team_cover" in report["summary"]
    for ep in report["episodes"]:
        names = ("cover", "overlap", "energy", "collision", "team_cover")
        parts = sum(ep[f"return_{n}"] for n in names)
        assert ep["return"] == pytest.approx(parts, abs=1e-3)
        assert ep["return_team_cover"] > 0  # the team covers cells in every episode
