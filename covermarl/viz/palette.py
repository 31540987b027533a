"""Colours shared by every picture (the paper's Figure 1: grey static obstacles, yellow
dynamic obstacles, purple agents), as RGB floats in [0, 1]."""

from __future__ import annotations

import numpy as np

FREE = (1.0, 1.0, 1.0)
"""Uncovered free cell."""
STATIC = (0.55, 0.55, 0.55)
"""Static obstacle (grey)."""
DYNAMIC = (0.98, 0.80, 0.10)
"""Dynamic obstacle (yellow)."""
AGENT = (0.46, 0.27, 0.65)
"""Default agent colour (purple); `agent_color` varies it per id."""
GRID_LINE = (0.85, 0.85, 0.85)
"""Cell borders."""
HEAT_CMAP = "viridis"
"""Matplotlib colour map of the visitation heatmaps."""
VISIT_CMAP = "Blues"
"""Colour map of the visit heat under the agents in episode frames."""

# distinct hues for agent ids, purple first, blue last (it hides on the blue visit heat)
_AGENT_COLORS = (
    (0.46, 0.27, 0.65),
    (0.84, 0.15, 0.16),
    (0.17, 0.63, 0.17),
    (1.00, 0.50, 0.05),
    (0.55, 0.34, 0.29),
    (0.89, 0.47, 0.76),
    (0.74, 0.74, 0.13),
    (0.09, 0.75, 0.81),
    (0.12, 0.47, 0.71),
)


def agent_color(i: int) -> tuple[float, float, float]:
    """RGB colour of agent `i` (cycles after 9 agents)."""
    if i < 0:
        raise ValueError(f"agent index must be >= 0, got {i}")
    return _AGENT_COLORS[i % len(_AGENT_COLORS)]


def agent_colors(k: int) -> np.ndarray:
    """(k, 3) float RGB colours of agents 0..k-1."""
    return np.array([agent_color(i) for i in range(k)], dtype=np.float64)
