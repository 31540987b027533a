"""The PettingZoo face: seeding over whole episodes, spaces, infos, render, presets (the
PettingZoo test kit is in test_pettingzoo_kit.py)."""

from __future__ import annotations

from typing import Any

import matplotlib
import numpy as np
import pytest

import covermarl
from covermarl.env import CoverageCore, EnvConfig, load_env_preset
from covermarl.env.pettingzoo import INFO_KEYS, CoverageParallelEnv
from covermarl.env.types import REWARD_TERMS

CONFIGS: list[dict[str, Any]] = [
    {"height": 6, "width": 6, "n_static_obstacles": 4, "max_steps": 30},
    {
        "height": 5,
        "width": 8,
        "n_static_obstacles": 6,
        "n_agents": 2,
        "observation": "pil",
        "window": 3,
        "max_steps": 25,
    },
    {
        "height": 6,
        "width": 6,
        "n_static_obstacles": 3,
        "battery_capacity": 0.6,
        "n_dynamic_obstacles": 2,
        "window": 7,
        "max_steps": 40,
    },
    {
        "layout": ["..#..", ".....", "#...."],
        "n_agents": 2,
        "agent_starts": [[0, 0], [2, 4]],
        "n_dynamic_obstacles": 1,
        "dynamic_starts": [[2, 1]],
        "max_steps": 20,
    },
    # the coverage minimap as an extra observation key (a finite comm range: own knowledge)
    {
        "height": 7,
        "width": 6,
        "n_static_obstacles": 4,
        "n_agents": 2,
        "n_dynamic_obstacles": 1,
        "coverage_map": 3,
        "comm_range": 1,
        "max_steps": 25,
    },
]


def sample(env: CoverageParallelEnv, obs: dict, rng: np.random.Generator) -> dict[str, int]:
    """Random allowed actions for the live agents."""
    out = {}
    for a in env.agents:
        allowed = np.flatnonzero(obs[a]["action_mask"])
        out[a] = int(rng.choice(allowed))
    return out


def play_episode(env: CoverageParallelEnv, seed: int) -> list[Any]:
    """Every output of one episode with seeded random allowed actions."""
    obs, infos = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    trace: list[Any] = [obs, infos, env.state()]
    while env.agents:
        out = env.step(sample(env, obs, rng))
        obs = out[0]
        trace.extend([*out, env.state()])
    return trace


def same(a: Any, b: Any) -> bool:
    """Deep equality of nested dicts/lists of arrays and floats."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return bool(np.array_equal(a, b))


def test_same_seed_same_whole_episodes_and_pz_equals_the_core() -> None:
    fields = CONFIGS[2]
    env1, env2 = covermarl.parallel_env(**fields), covermarl.parallel_env(**fields)
    for seed in (0, 7):
        t1, t2 = play_episode(env1, seed), play_episode(env2, seed)
        assert len(t1) > 12 and same(t1, t2)
    assert not same(play_episode(env1, 1)[2], play_episode(env2, 2)[2])
    # the adapter's state is the core's global state for the same seed
    env1.reset(seed=5)
    core = CoverageCore(EnvConfig.from_dict(fields), 1)
    o = core.reset(5)
    flat = np.concatenate([o.state_grid[0].ravel(), o.state_vector[0]])
    assert np.array_equal(env1.state(), flat)


def test_observation_layout_spaces_and_infos() -> None:
    env = covermarl.parallel_env(**CONFIGS[2])
    obs, infos = env.reset(seed=3)
    grid = env.core.last_obs.grid[0]
    z = env.config.window
    assert env.observation_space("agent_0") is env.observation_space("agent_0")
    assert env.metadata["name"] == "covermarl_coverage_v0"
    for i, a in enumerate(env.possible_agents):
        o = obs[a]
        assert o["observation"].shape == (3 * z * z + 4,)
        assert np.array_equal(o["observation"][: 3 * z * z].reshape(3, z, z), grid[i])
        assert o["observation"][3 * z * z + 3] == 1.0  # full battery
        assert o["action_mask"].dtype == np.int8
        assert env.observation_space(a).contains(o)
        assert infos[a]["battery"] == pytest.approx(0.6)
    assert env.state_space.contains(env.state())
    obs, rew, _, _, infos = env.step({a: 4 for a in env.agents})
    for a in env.possible_agents:
        info = infos[a]
        assert list(info) == list(INFO_KEYS)  # flat, every value a float
        assert all(type(v) is float for v in info.values())
        assert info["reward_energy"] == pytest.approx(-0.15)
        terms = [info[f"reward_{n}"] for n in REWARD_TERMS]
        assert rew[a] == pytest.approx(sum(terms))
        assert info["coverage"] == pytest.approx(3 / 33)


def test_the_coverage_map_key_is_the_cores_minimap() -> None:
    assert (
        "coverage_map"
        not in covermarl.parallel_env(**CONFIGS[0]).observation_space("agent_0").spaces
    )
    env = covermarl.parallel_env(**CONFIGS[4])
    space = env.observation_space("agent_0")["coverage_map"]
    assert space.shape == (2, 3, 3) and space.dtype == np.float32
    obs, _ = env.reset(seed=4)
    core = CoverageCore(env.config, 1)
    o = core.reset(4)
    rng = np.random.default_rng(0)
    for _ in range(6):
        for i, a in enumerate(env.possible_agents):
            assert env.observation_space(a).contains(obs[a])
            assert np.array_equal(obs[a]["coverage_map"], o.coverage_map[0, i])
        actions = sample(env, obs, rng)
        obs = env.step(actions)[0]
        o = core.step(np.array([[actions[a] for a in env.possible_agents]])).obs
    assert any(obs[a]["coverage_map"][0].sum() > 0 for a in obs)


def test_dead_agent_is_removed_then_the_episode_ends() -> None:
    env = covermarl.parallel_env(
        layout=[".....", "....."],
        n_agents=2,
        agent_starts=[[0, 0], [0, 4]],
        battery_capacity=0.22,
        max_steps=20,
    )
    env.reset(seed=0)
    env.step({"agent_0": 3, "agent_1": 4})  # agent_0 right
    _, _, term, _, _ = env.step({"agent_0": 3, "agent_1": 4})
    assert term == {"agent_0": True, "agent_1": False}
    assert env.agents == ["agent_1"]
    obs, _, _, _, infos = env.step({"agent_1": 4})
    assert set(obs) == {"agent_1"} and infos["agent_1"]["battery"] == pytest.approx(0.22)
    # agent_1 walks left to (0,3), then into the dead agent_0 at (0,2): blocked, -10
    env.step({"agent_1": 2})
    assert env.core.world.agent_pos[0].tolist() == [[0, 2], [0, 3]]
    infos = env.step({"agent_1": 2})[4]
    assert infos["agent_1"]["reward_collision"] == -10
    assert env.agents == []  # its battery ran out too
    with pytest.raises(covermarl.env.EnvStateError, match="ended"):
        env.step({})


def test_truncation_at_max_steps() -> None:
    env = covermarl.parallel_env(height=8, width=8, n_static_obstacles=0, n_agents=1, max_steps=5)
    env.reset(seed=0)
    for t in range(5):
        _, _, term, trunc, _ = env.step({"agent_0": 4})
        assert trunc == {"agent_0": t == 4} and term == {"agent_0": False}
    assert env.agents == []


def test_reset_options_layout_and_agent_starts() -> None:
    env = covermarl.parallel_env(height=3, width=4, n_static_obstacles=2, n_agents=2)
    layout = ["....", ".##.", "...."]
    env.reset(seed=0, options={"layout": layout, "agent_starts": [[0, 0], [2, 3]]})
    assert env.core.world.static[0].tolist() == [[c == "#" for c in row] for row in layout]
    assert env.core.world.agent_pos[0].tolist() == [[0, 0], [2, 3]]
    env.reset(seed=0)  # options apply to one reset only
    assert env.core.world.static[0].sum() == 2 and env.config.layout is None
    with pytest.raises(covermarl.config_io.ConfigError, match="3x3"):
        env.reset(options={"layout": ["...", "...", "..."]})
    obs, _ = env.reset(seed=1)  # a refused option leaves the env usable
    assert env.observation_space("agent_0").contains(obs["agent_0"])


def test_render_modes() -> None:
    env = covermarl.parallel_env(render_mode="rgb_array", **CONFIGS[2])
    obs, _ = env.reset(seed=2)
    first = env.render()
    assert isinstance(first, np.ndarray)
    assert first.shape == (6 * 16, 6 * 16, 3) and first.dtype == np.uint8
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs = env.step(sample(env, obs, rng))[0]
    later = env.render()
    assert isinstance(later, np.ndarray) and not np.array_equal(first, later)
    text = covermarl.parallel_env(render_mode="ansi", **CONFIGS[3])
    text.reset(seed=0)
    frame = text.render()
    assert isinstance(frame, str)
    assert frame.splitlines() == ["t=0 coverage=15.4%", "0.#..", ".....", "#X..1"]
    with pytest.raises(ValueError, match="render_mode"):
        covermarl.parallel_env(render_mode="rgb")


def test_human_render_mode_is_offered_and_draws_nothing_headless() -> None:
    env = covermarl.parallel_env(render_mode="human", **CONFIGS[3])
    assert "human" in env.metadata["render_modes"]
    env.reset(seed=0)  # draws (or, headless, skips) at every reset and step
    assert env.render() is None
    window = env._window
    assert window is not None and window.drawing is (matplotlib.get_backend().lower() != "agg")
    env.step({a: 4 for a in env.agents})
    env.close()
    assert env._window is None


def test_human_render_draws_every_frame_in_a_window_and_closes_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The drawing path itself, headless: the Agg canvas stands in for a window (pyplot is
    told the backend is an interactive one; show and pause are recorded, not run)."""
    import matplotlib.pyplot as plt

    from covermarl.env.render import rgb_frame

    plt.switch_backend("agg")  # never a real window, even where a display exists
    calls: dict[str, list[Any]] = {"show": [], "pause": []}
    monkeypatch.setattr(plt, "get_backend", lambda: "TkAgg")
    monkeypatch.setattr(plt, "show", lambda *a, **k: calls["show"].append(k))
    monkeypatch.setattr(plt, "pause", lambda s: calls["pause"].append(s))
    env = covermarl.parallel_env(render_mode="human", **CONFIGS[3])
    env.reset(seed=0)
    window = env._window
    assert window is not None and window.drawing is True
    fig = window._fig
    assert plt.fignum_exists(fig.number) and fig.get_label() == env.metadata["name"]
    first = rgb_frame(env.core.world, 0)
    assert np.array_equal(window._image.get_array(), first)
    assert calls["show"] == [{"block": False}] and calls["pause"] == [
        1 / env.metadata["render_fps"]
    ]
    # every step redraws the same window with the new frame
    for _ in range(3):  # each agent takes its first allowed move (NoOp when boxed in)
        masks = {a: o["action_mask"] for a, o in env._agent_obs(env.agents).items()}
        env.step({a: int(np.flatnonzero(m)[0]) for a, m in masks.items()})
    assert window._fig is fig and len(calls["show"]) == 1 and len(calls["pause"]) == 4
    now = rgb_frame(env.core.world, 0)
    assert np.array_equal(window._image.get_array(), now) and not np.array_equal(now, first)
    assert env.render() is None and len(calls["pause"]) == 5
    env.close()
    assert env._window is None and not plt.fignum_exists(fig.number)
    env.close()  # closing twice is fine


def test_human_render_without_a_display_warns_once_and_stops_drawing(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import matplotlib.pyplot as plt

    def no_display(*args: Any, **kwargs: Any) -> Any:
        raise RuntimeError("no $DISPLAY")

    monkeypatch.setattr(plt, "get_backend", lambda: "TkAgg")
    monkeypatch.setattr(plt, "subplots", no_display)
    env = covermarl.parallel_env(render_mode="human", **CONFIGS[3])
    with pytest.warns(UserWarning, match="cannot open a window .*no \\$DISPLAY"):
        env.reset(seed=0)
    assert env._window is not None and env._window.drawing is False
    env.step({a: 4 for a in env.agents})  # no second try, no second warning
    env.close()


def test_max_cycles_is_max_steps() -> None:
    env = covermarl.parallel_env(max_cycles=7)
    assert env.config.max_steps == 7
    assert covermarl.parallel_env(max_cycles=7, max_steps=7).config.max_steps == 7
    with pytest.raises(covermarl.config_io.ConfigError, match="max_cycles"):
        covermarl.parallel_env(max_cycles=7, max_steps=8)


def test_presets_and_config_files_with_overrides(tmp_path: Any) -> None:
    env = covermarl.parallel_env("paper-10x10", window=5, max_cycles=30)
    base = load_env_preset("paper-10x10")
    assert env.config == base.replace(window=5, max_steps=30)
    path = tmp_path / "mine.yaml"
    path.write_text("env:\n  height: 7\n  width: 6\n  n_static_obstacles: 3\n")
    env = covermarl.parallel_env(path, n_agents=2, render_mode="ansi")
    assert (env.config.height, env.config.width, env.config.n_agents) == (7, 6, 2)
    assert env.render_mode == "ansi"
    with pytest.raises(covermarl.config_io.ConfigError, match="unknown preset 'nope'"):
        covermarl.parallel_env("nope")
    with pytest.raises(covermarl.config_io.ConfigError, match="does not exist"):
        covermarl.parallel_env(tmp_path / "missing.yaml")
    with pytest.raises(covermarl.config_io.ConfigError, match="unknown key"):
        covermarl.parallel_env("paper-10x10", windw=5)
