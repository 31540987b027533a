"""Pictures: frame arrays, GIFs, static plots and the render CLI."""

from __future__ import annotations

import itertools

import imageio.v3 as imageio
import numpy as np
import pytest
import yaml

from covermarl.cli import main
from covermarl.cli import policies as P
from covermarl.config_io import to_dict
from covermarl.env.config import EnvConfig
from covermarl.env.core import CoverageCore
from covermarl.evaluation.evaluate import evaluate_policy
from covermarl.viz import palette, plots, render

LAYOUT = (".....", ".#...", ".....", "...#.")
TINY = EnvConfig(layout=LAYOUT, n_agents=2, n_dynamic_obstacles=1, max_steps=10, window=3)


class RandomPolicy:
    """Uniform over allowed actions."""

    name = "rnd"

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, obs, world):
        return (self.rng.random(obs.mask.shape) * obs.mask).argmax(-1)


def test_cell_colors_mark_obstacles_and_heat():
    static = np.array([[True, False], [False, False]])
    visits = np.array([[0, 0], [1, 9]])
    img = render.cell_colors(static, visits)
    assert img.shape == (2, 2, 3) and img.dtype == np.float64
    np.testing.assert_allclose(img[0, 0], palette.STATIC)
    np.testing.assert_allclose(img[0, 1], palette.FREE)
    assert img[1, 1].sum() < img[1, 0].sum()  # more visits, darker blue


def test_frames_have_one_shape_and_change_over_the_episode():
    frames = render.episode_frames(RandomPolicy(), TINY, seed=3, dpi=40)
    assert 2 <= len(frames) <= TINY.max_steps + 1
    shape = frames[0].shape
    assert len(shape) == 3 and shape[2] == 3
    assert all(f.shape == shape and f.dtype == np.uint8 for f in frames)
    # the title's step counter changes every frame; the grid (below the title) changes too
    assert all(not np.array_equal(a, b) for a, b in itertools.pairwise(frames))
    top = shape[0] // 5
    assert not np.array_equal(frames[0][top:], frames[-1][top:])


def test_renderer_draws_the_given_env_of_a_batch():
    core = CoverageCore(TINY, 2, autoreset=False)
    core.reset([1, 2])
    r = render.FrameRenderer(TINY, dpi=40)
    a, b = r.render(core.world, 0), r.render(core.world, 1)
    assert a.shape != b.shape or not np.array_equal(
        a, b
    )  # tight bbox: sizes may differ  # different starts
    with pytest.raises(IndexError, match="env index"):
        r.render(core.world, 2)


def test_gif_has_every_frame(tmp_path):
    out = render.render_episode_gif(RandomPolicy(), TINY, 5, tmp_path / "ep.gif", fps=4)
    frames = imageio.imread(out, index=None)
    assert frames.ndim == 4 and frames.shape[0] > 1
    assert frames.shape[0] == len(render.episode_frames(RandomPolicy(), TINY, 5, dpi=80))
    with pytest.raises(ValueError, match="fps"):
        render.write_gif([frames[0][..., :3]], tmp_path / "x.gif", fps=0)


def test_render_cli_writes_a_gif(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(P, "resolve_policy", lambda spec, cfg, **kw: RandomPolicy())
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump({"env": to_dict(TINY)}))
    out = tmp_path / "anim" / "ep.gif"
    argv = ["render", "--policy", "x", "--config", str(cfg), "--seed", "1", "--out", str(out)]
    assert main(argv) == 0
    assert imageio.imread(out, index=None).shape[0] > 1
    assert "frames" in capsys.readouterr().out


def _png(path):
    img = imageio.imread(path)
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] in (3, 4)
    return img


def test_static_plots_write_images(tmp_path):
    rep = evaluate_policy(RandomPolicy(), TINY, episodes=4, record_visits=True)
    visits = np.array(rep["visits"]["mean"])
    static = np.array(rep["visits"]["static_fraction"])
    a = _png(plots.visitation_heatmap(visits, static, tmp_path / "h.png"))
    b = _png(plots.visitation_heatmap(visits * 0, static, tmp_path / "h0.png"))
    assert a.shape != b.shape or not np.array_equal(a, b)  # tight bbox: sizes may differ
    curve = plots.curve_arrays(rep["summary"]["coverage_curve"])
    assert curve[0].shape == (TINY.max_steps + 1,)
    _png(plots.coverage_curves({"rnd": curve, "again": curve}, tmp_path / "c.png"))
    other = {**rep, "policy": "other"}
    _png(plots.policy_bars([rep, other], "steps_to_100", tmp_path / "b.png"))  # censored
    _png(plots.policy_bars([rep, other], "coverage_pct", tmp_path / "b2.png"))
    with pytest.raises(ValueError, match="alike"):
        plots.visitation_heatmap(visits, static[:2], tmp_path / "bad.png")
    with pytest.raises(KeyError, match="nope"):
        plots.policy_bars([rep], "nope", tmp_path / "bad.png")


def test_training_curves_from_a_dict_and_a_csv(tmp_path):
    n = 30
    data = {
        "episode": list(range(n)),
        "return_mean": list(np.linspace(-5, 20, n)),
        "coverage": list(np.linspace(0.3, 0.9, n)),
    }
    _png(plots.training_curves(data, tmp_path / "t.png"))
    csv = tmp_path / "log.csv"
    lines = ["episode,return_mean,eval_coverage_pct"]
    lines += [f"{i},{i * 0.5},{'' if i % 5 else i}" for i in range(n)]  # eval every 5th row
    csv.write_text("\n".join(lines) + "\n")
    _png(plots.training_curves(csv, tmp_path / "t2.png", smooth=3))
    with pytest.raises(ValueError, match="no column"):
        plots.training_curves({"episode": [0, 1], "loss": [1.0, 0.5]}, tmp_path / "x.png")
    with pytest.raises(FileNotFoundError):
        plots.training_curves(tmp_path / "missing.csv", tmp_path / "x.png")


def test_smoothing_is_a_trailing_mean_that_skips_nan():
    y = np.array([1.0, 3.0, np.nan, 5.0])
    np.testing.assert_allclose(plots._smooth(y, 2), [1.0, 2.0, 3.0, 5.0])


def test_render_cli_with_a_planner_ends_the_episode_early(tmp_path):
    planners = pytest.importorskip("covermarl.planners")
    if "greedy" not in getattr(planners, "PLANNERS", ()):
        pytest.skip("the greedy planner is not available")
    static_cfg = TINY.replace(n_dynamic_obstacles=0, max_steps=40)
    cfg = tmp_path / "static.yaml"
    cfg.write_text(yaml.safe_dump({"env": to_dict(static_cfg)}))
    out = tmp_path / "greedy.gif"
    argv = ["render", "--policy", "greedy", "--config", str(cfg), "--out", str(out)]
    assert main(argv) == 0
    n = imageio.imread(out, index=None).shape[0]
    # full coverage terminates the episode: 18 free cells, 2 agents -> at least 8 steps
    assert 1 + 8 <= n < static_cfg.max_steps + 1
