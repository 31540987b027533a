"""make_planner: names, errors, the Policy protocol."""

import pytest

from covermarl.env import EnvConfig
from covermarl.planners import PLANNERS, make_planner
from covermarl.policy import Policy


def test_registry_names_build_policies() -> None:
    cfg = EnvConfig(height=6, width=6, n_static_obstacles=4, n_agents=2)
    assert PLANNERS == ("random", "greedy", "frontier", "darp")
    for name in PLANNERS:
        planner = make_planner(name, cfg, seed=3)
        assert isinstance(planner, Policy)
        assert planner.name == name


def test_unknown_planner_lists_names() -> None:
    with pytest.raises(
        ValueError, match=r"unknown planner 'astar'.*random, greedy, frontier, darp"
    ):
        make_planner("astar", EnvConfig())


def test_planner_needs_env_config() -> None:
    for name in PLANNERS:
        with pytest.raises(TypeError, match="EnvConfig"):
            make_planner(name, {"height": 5})  # type: ignore[arg-type]
