"""Frames of one env of a batched `World`: an RGB array and a text picture (pure NumPy).

`rgb_frame` colours: free cells white, shaded towards steel blue with their visit count
V_tot (unvisited cells stay white); static obstacles grey; dynamic obstacles yellow squares;
agents purple discs (a distinct shade per agent), drawn as squares once their battery is
empty. `ansi_frame` uses one character per cell (see its docstring). `HumanWindow` shows
rgb frames in a matplotlib window (the only part that imports matplotlib, lazily).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from covermarl.env.types import World

FREE = np.array([255, 255, 255], dtype=np.float64)
HEAT = np.array([70, 130, 180], dtype=np.float64)  # fully "hot" visited cell
STATIC = np.array([128, 128, 128], dtype=np.uint8)
DYNAMIC = np.array([230, 200, 0], dtype=np.uint8)
GRID_LINE = np.array([200, 200, 200], dtype=np.uint8)
_AGENT_DARK = np.array([75, 0, 130], dtype=np.float64)
_AGENT_LIGHT = np.array([200, 140, 255], dtype=np.float64)
_HEAT_SCALE = 3.0  # visits at which a cell is ~63% of the way to HEAT
_AGENT_CHARS = "0123456789abcdefghijklmnopqrstuvwxyz"


def agent_colours(k: int) -> np.ndarray:
    """(k, 3) uint8 distinct purple shades, darkest for agent 0."""
    f = np.linspace(0.0, 1.0, k)[:, None] if k > 1 else np.zeros((1, 1))
    return np.rint(_AGENT_DARK + f * (_AGENT_LIGHT - _AGENT_DARK)).astype(np.uint8)


def _check_index(world: World, env_index: int) -> None:
    n = world.static.shape[0]
    if not 0 <= env_index < n:
        raise IndexError(f"env_index {env_index} is outside 0..{n - 1}")


def rgb_frame(world: World, env_index: int = 0, cell: int = 16) -> np.ndarray:
    """(H*cell, W*cell, 3) uint8 picture of env `env_index` of `world`.

    Layers bottom to top: visit heat on free cells (1 - exp(-V/3) of the way from white to
    steel blue), grey static obstacles, 1-pixel grid lines (cell >= 4), yellow dynamic
    obstacles, purple agents (discs while alive, squares once the battery is empty).
    """
    if cell < 1:
        raise ValueError(f"cell must be >= 1 pixel, got {cell}")
    _check_index(world, env_index)
    static = world.static[env_index]  # (H,W)
    visits = world.visits[env_index].astype(np.float64)
    heat = 1.0 - np.exp(-visits / _HEAT_SCALE)  # (H,W) in [0,1)
    colour = np.rint(FREE + heat[..., None] * (HEAT - FREE)).astype(np.uint8)  # (H,W,3)
    colour[static] = STATIC
    frame = np.repeat(np.repeat(colour, cell, axis=0), cell, axis=1)  # (H*cell,W*cell,3)
    if cell >= 4:
        frame[::cell] = GRID_LINE
        frame[:, ::cell] = GRID_LINE
    inset = max(cell // 8, 0)  # margin so neighbouring sprites stay apart
    lo, hi = inset, cell - inset
    for r, c in world.dyn_pos[env_index]:
        frame[r * cell + lo : r * cell + hi, c * cell + lo : c * cell + hi] = DYNAMIC
    yy, xx = np.mgrid[0:cell, 0:cell] + 0.5
    disc = (yy - cell / 2) ** 2 + (xx - cell / 2) ** 2 <= (cell / 2 - inset) ** 2  # (cell,cell)
    square = np.zeros((cell, cell), dtype=bool)
    square[inset : cell - inset, inset : cell - inset] = True
    shades = agent_colours(world.agent_pos.shape[1])
    for i, (r, c) in enumerate(world.agent_pos[env_index]):
        sprite = disc if world.alive[env_index, i] else square
        block = frame[r * cell : (r + 1) * cell, c * cell : (c + 1) * cell]
        block[sprite] = shades[i]
    return frame


def ansi_frame(world: World, env_index: int = 0) -> str:
    """Text picture of env `env_index`: a header line (step, coverage), then one line per row.

    Characters: `#` static obstacle, `.` unvisited free cell, `+` visited free cell, `X`
    dynamic obstacle, agent i as `0-9a-z` (index modulo 36; letters turn upper case once the
    agent's battery is empty).
    """
    _check_index(world, env_index)
    static, visits = world.static[env_index], world.visits[env_index]
    chars = np.where(static, "#", np.where(visits > 0, "+", ".")).astype("<U1")  # (H,W)
    for r, c in world.dyn_pos[env_index]:
        chars[r, c] = "X"
    for i, (r, c) in enumerate(world.agent_pos[env_index]):
        ch = _AGENT_CHARS[i % len(_AGENT_CHARS)]
        chars[r, c] = ch if world.alive[env_index, i] else ch.upper()
    cov = float(world.covered[env_index] / world.free_cells[env_index])
    header = f"t={int(world.t[env_index])} coverage={100 * cov:.1f}%"
    return "\n".join([header, *("".join(row) for row in chars)])


# matplotlib backends that cannot open a window (headless machines, file output)
_NON_INTERACTIVE = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}


class HumanWindow:
    """A matplotlib window showing `rgb_frame`s (`render_mode="human"`). On a non-interactive
    backend (no display: matplotlib falls back to Agg) it draws nothing, so headless runs
    and CI do not fail; `drawing` says which case holds once the first frame came."""

    def __init__(self, title: str, fps: float) -> None:
        self.title, self.pause = title, 1.0 / fps
        self.drawing: bool | None = None
        self._fig: Any = None
        self._image: Any = None

    def show(self, frame: np.ndarray) -> None:
        """Draw `frame` (H,W,3) uint8, replacing the previous one."""
        import matplotlib.pyplot as plt  # lazily: only "human" mode needs pyplot

        if self.drawing is None:
            self.drawing = plt.get_backend().lower() not in _NON_INTERACTIVE
        if not self.drawing:
            return
        if self._fig is None or not plt.fignum_exists(self._fig.number):
            try:
                self._fig, ax = plt.subplots(num=self.title)
            except Exception as err:  # an interactive backend that finds no display
                msg = f"render_mode='human' cannot open a window ({err}); not drawing"
                warnings.warn(msg, stacklevel=3)
                self.drawing = False
                return
            ax.set_axis_off()
            self._image = ax.imshow(frame)
            plt.show(block=False)
        else:
            self._image.set_data(frame)
        self._fig.canvas.draw_idle()
        plt.pause(self.pause)

    def close(self) -> None:
        """Close the window (if one was opened)."""
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None
