"""`EnvConfig`: every knob of the coverage environment, validated at construction."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from covermarl.config_io import ConfigError, configs_dir, from_dict, load_yaml

MapGenerator = Literal["random", "warehouse"]
ObservationKind = Literal["pil", "etr"]
InvalidAction = Literal["raise", "noop"]


@dataclass(frozen=True)
class EnvConfig:
    """Configuration of the multi-agent coverage environment (paper sections 3 and 5.1)."""

    height: int = 10
    """Grid rows M. Ignored (taken from the layout) when `layout` is given."""
    width: int = 10
    """Grid columns N. Ignored (taken from the layout) when `layout` is given."""
    layout: tuple[str, ...] | None = None
    """Fixed map as rows of `#` (static obstacle) and `.` (free); None = generate per episode."""
    n_static_obstacles: int = 15
    """Static obstacle cells the generator places (paper: 15 on 10x10, 40 on 20x20)."""
    map_generator: MapGenerator = "random"
    """`random`: uniform scatter; `warehouse`: shelf segments in rows separated by aisles."""
    n_agents: int = 3
    """Team size k (paper: 3 on 10x10, 5 on 20x20)."""
    agent_starts: tuple[tuple[int, int], ...] | None = None
    """Fixed (row, col) start per agent; None = distinct random free cells per episode."""
    n_dynamic_obstacles: int = 0
    """Obstacles doing a seeded random walk over free cells, moving before the agents."""
    dynamic_starts: tuple[tuple[int, int], ...] | None = None
    """Fixed (row, col) start per dynamic obstacle; None = random free cells per episode."""
    max_steps: int = 90
    """Horizon: the episode is truncated after this many steps (paper: 90 / 140)."""
    observation: ObservationKind = "etr"
    """`pil`: one channel of cell codes + position; `etr`: 3 channels incl. visit counts."""
    window: int = 5
    """Side z of the square perception window centred on the agent (odd, >= 3)."""
    battery_capacity: float | None = None
    """Energy budget B_k per agent; None = unlimited. An empty battery terminates the agent."""
    idle_drain: float = 0.0
    """Battery drained by a NoOp step (moves drain lambda1 * d)."""
    reward_cover: float = 10.0
    """R_cover for entering a cell with V_tot = 0."""
    overlap_scale: float = 0.5
    """R_overlap = -min(overlap_scale * V_tot^overlap_power, overlap_cap) on a revisit."""
    overlap_power: float = 1.5
    """Exponent of the overlap penalty."""
    overlap_cap: float = 5.0
    """Largest overlap penalty magnitude."""
    lambda1: float = 0.11
    """Energy per unit distance: R_energy = -(lambda1 d + lambda2 theta) for a move attempt."""
    lambda2: float = 0.0
    """Energy per degree of turn (no rotation actions here, so theta = 0)."""
    lambda3: float = 0.15
    """Energy penalty for a NoOp step."""
    collision_penalty: float = 10.0
    """Magnitude of R_collision when the target cell was occupied (the move failed)."""
    proximity_penalty: float = 1.0
    """Magnitude of R_collision when a dynamic obstacle is within `d_margin` after the move."""
    d_margin: int = 1
    """Manhattan margin to dynamic obstacles (inside the window) that triggers the -1 penalty."""
    invalid_action: InvalidAction = "raise"
    """A masked action raises ValueError (`raise`) or is played as NoOp (`noop`)."""
    map_file: str | None = None
    """Map file read into `layout` by `covermarl.env.load_map` (MovingAI `.map`, ROS map_server
    `.yaml`, covermarl floor-plan `.yaml`; relative paths: working directory, then configs/).
    A floor plan's dynamic obstacles apply when the config sets none. Not read again when
    `layout` is also given (a config written back by `to_dict` carries both)."""
    cell_size_m: float | None = None
    """Cell side in meters (the agent diameter d_a) for metric map files; None = the file's
    own (ROS: its resolution, floor plan: its `agent_diameter_m`). Only with `map_file`."""
    comm_range: int | None = None
    """Communication range in cells (Chebyshev distance). None = unlimited: every agent's
    visit channel is the team's V_tot (the paper). An integer r >= 0: each agent sees its own
    visit map, merged (cell-wise max) with every teammate linked to it by a chain of agents
    within r of each other at any step so far; 0 = no communication (see `CoverageCore`).
    Changes the ETR visits channel (PIL windows have none) and `coverage_map`."""
    coverage_map: int = 0
    """Side G (odd, >= 3) of an egocentric downsampled map of the whole grid in
    `Observation.coverage_map` (E,k,2,G,G): covered and free fraction of each block; 0 = off."""

    def __post_init__(self) -> None:
        if self.map_file is not None and self.layout is None:
            self._read_map_file()
        elif self.cell_size_m is not None and self.map_file is None:
            raise ConfigError("cell_size_m needs a map_file")
        if self.layout is not None:
            rows = [str(r) for r in self.layout]
            if not rows or not rows[0]:
                raise ConfigError("layout must have at least one non-empty row")
            if len({len(r) for r in rows}) != 1:
                lengths = [len(r) for r in rows]
                raise ConfigError(f"layout is ragged: row lengths {lengths}")
            bad = sorted({c for r in rows for c in r} - {"#", "."})
            if bad:
                raise ConfigError(f"layout has unknown characters {bad}; use '#' and '.'")
            object.__setattr__(self, "layout", tuple(rows))
            object.__setattr__(self, "height", len(rows))
            object.__setattr__(self, "width", len(rows[0]))
        if self.height < 1 or self.width < 1:
            raise ConfigError(f"grid must be at least 1x1, got {self.height}x{self.width}")
        if self.window < 3 or self.window % 2 == 0:
            raise ConfigError(f"window must be odd and >= 3, got {self.window}")
        if self.n_agents < 1:
            raise ConfigError(f"n_agents must be >= 1, got {self.n_agents}")
        if self.max_steps < 1:
            raise ConfigError(f"max_steps must be >= 1, got {self.max_steps}")
        if self.n_static_obstacles < 0 or self.n_dynamic_obstacles < 0:
            raise ConfigError("obstacle counts must be >= 0")
        if self.d_margin < 0:
            raise ConfigError(f"d_margin must be >= 0, got {self.d_margin}")
        if self.battery_capacity is not None and self.battery_capacity <= 0:
            raise ConfigError(f"battery_capacity must be > 0 or None, got {self.battery_capacity}")
        if self.idle_drain < 0:
            raise ConfigError(f"idle_drain must be >= 0, got {self.idle_drain}")
        if self.comm_range is not None and self.comm_range < 0:
            raise ConfigError(f"comm_range must be >= 0 or None, got {self.comm_range}")
        if self.coverage_map != 0 and (self.coverage_map < 3 or self.coverage_map % 2 == 0):
            raise ConfigError(f"coverage_map must be 0 or odd and >= 3, got {self.coverage_map}")
        free = self.free_cell_count()
        if self.n_agents + self.n_dynamic_obstacles > free:
            raise ConfigError(
                f"{self.n_agents} agents + {self.n_dynamic_obstacles} dynamic obstacles do not "
                f"fit on {free} free cells"
            )
        if self.agent_starts is not None:
            starts = tuple((int(r), int(c)) for r, c in self.agent_starts)
            object.__setattr__(self, "agent_starts", starts)
            if len(starts) != self.n_agents:
                raise ConfigError(
                    f"agent_starts has {len(starts)} cells for {self.n_agents} agents"
                )
            if len(set(starts)) != len(starts):
                raise ConfigError(f"agent_starts are not distinct: {starts}")
            for r, c in starts:
                if not (0 <= r < self.height and 0 <= c < self.width):
                    raise ConfigError(f"agent start {(r, c)} is outside the grid")
                if self.layout is not None and self.layout[r][c] == "#":
                    raise ConfigError(f"agent start {(r, c)} is on a static obstacle")
        if self.dynamic_starts is not None:
            dyn = tuple((int(r), int(c)) for r, c in self.dynamic_starts)
            object.__setattr__(self, "dynamic_starts", dyn)
            if len(dyn) != self.n_dynamic_obstacles:
                raise ConfigError(
                    f"dynamic_starts has {len(dyn)} cells for {self.n_dynamic_obstacles} "
                    "dynamic obstacles"
                )
            if len(set(dyn)) != len(dyn):
                raise ConfigError(f"dynamic_starts are not distinct: {dyn}")
            clash = sorted(set(dyn) & set(self.agent_starts or ()))
            if clash:
                raise ConfigError(f"dynamic_starts {clash} are also agent starts")
            for r, c in dyn:
                if not (0 <= r < self.height and 0 <= c < self.width):
                    raise ConfigError(f"dynamic obstacle start {(r, c)} is outside the grid")
                if self.layout is not None and self.layout[r][c] == "#":
                    raise ConfigError(f"dynamic obstacle start {(r, c)} is on a static obstacle")

    def _read_map_file(self) -> None:
        """Set `layout` (and a floor plan's dynamic obstacles) from `map_file`."""
        from covermarl.env.mapfiles import read_map

        data = read_map(str(self.map_file), self.cell_size_m)
        object.__setattr__(self, "layout", data.layout)
        if data.n_dynamic_obstacles and not self.n_dynamic_obstacles and not self.dynamic_starts:
            object.__setattr__(self, "n_dynamic_obstacles", data.n_dynamic_obstacles)
            object.__setattr__(self, "dynamic_starts", data.dynamic_starts)

    def free_cell_count(self) -> int:
        """Free cells of the map this config produces (fixed layout or generator count)."""
        if self.layout is not None:
            return sum(r.count(".") for r in self.layout)
        return self.height * self.width - self.n_static_obstacles

    @property
    def num_agents(self) -> int:
        """Alias of `n_agents`."""
        return self.n_agents

    def replace(self, **changes: Any) -> EnvConfig:
        """A copy with some fields changed (validated again); a new `map_file` is read."""
        if "map_file" in changes or "cell_size_m" in changes:
            changes.setdefault("layout", None)
        if "layout" in changes and changes["layout"] is not None:
            changes.setdefault("height", len(changes["layout"]))
            changes.setdefault("width", len(changes["layout"][0]))
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EnvConfig:
        """Build from a mapping; unknown keys raise `ConfigError`."""
        return from_dict(cls, data, where="env")


def preset_path(name: str) -> Path:
    """Path of `configs/<name>.yaml`; unknown names raise `ConfigError` listing the presets."""
    path = configs_dir() / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in configs_dir().glob("*.yaml"))
        raise ConfigError(f"unknown preset {name!r}; presets: {known}")
    return path


def load_env_preset(name: str) -> EnvConfig:
    """The `env` section of preset `name` as an `EnvConfig`."""
    data = load_yaml(preset_path(name))
    return EnvConfig.from_dict(data.get("env", data))
