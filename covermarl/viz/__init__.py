"""Pictures (matplotlib on an Agg canvas, imageio for GIFs): visitation heatmaps, coverage
curves with CI bands, policy bar charts, training curves and episode animations."""

from covermarl.viz.plots import (
    coverage_curves,
    policy_bars,
    training_curves,
    visitation_heatmap,
)
from covermarl.viz.render import FrameRenderer, episode_frames, render_episode_gif, write_gif

__all__ = [
    "FrameRenderer",
    "coverage_curves",
    "episode_frames",
    "policy_bars",
    "render_episode_gif",
    "training_curves",
    "visitation_heatmap",
    "write_gif",
]
