"""Fixed test maps for the planners, built in code (no downloads): a MovingAI-style
warehouse, 8x8-room floors and 20x20 maps of 2x2 obstacle blocks.

Each builder returns a layout (rows of `#` obstacle / `.` free) for `EnvConfig(layout=...)`;
every map has one 4-connected free region.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from covermarl.env.maps import grid_to_layout


def warehouse_layout(
    shelf_rows: int = 20,
    shelf_cols: int = 10,
    shelf_len: int = 10,
    aisle: int = 2,
    margin: int = 21,
) -> tuple[str, ...]:
    """Shelf rows one cell deep, as in the MovingAI `warehouse-10-20-10-2-1` benchmark map:
    `shelf_rows` x `shelf_cols` shelves of `shelf_len` cells, `aisle`-wide aisles between
    them, open floor of `margin` columns left and right. The defaults give 63 x 161."""
    h = 2 + shelf_rows * (1 + aisle) + 1
    block_w = shelf_cols * shelf_len + (shelf_cols - 1) * aisle
    w = 2 * margin + block_w + 1
    grid = np.zeros((h, w), dtype=bool)
    for i in range(shelf_rows):
        r = 2 + i * (1 + aisle)
        for j in range(shelf_cols):
            c = margin + j * (shelf_len + aisle)
            grid[r, c : c + shelf_len] = True
    return grid_to_layout(grid)


def room_layout(
    rooms: int = 8, room: int = 3, extra_doors: float = 0.3, seed: int = 0
) -> tuple[str, ...]:
    """A floor of `rooms` x `rooms` rooms of `room` x `room` cells behind 1-cell walls
    (like MovingAI `room-32-32-4`: (room + 1) * rooms cells a side), joined by 1-cell doors
    along a random spanning tree of the rooms plus a fraction `extra_doors` of the other
    walls between neighbouring rooms. Seeded, deterministic."""
    rng = np.random.default_rng(seed)
    step = room + 1
    n = rooms * step
    grid = np.zeros((n, n), dtype=bool)
    for i in range(1, rooms):
        grid[i * step - 1, :] = True
        grid[:, i * step - 1] = True
    walls = [((i, j), (i, j + 1)) for i in range(rooms) for j in range(rooms - 1)]
    walls += [((i, j), (i + 1, j)) for i in range(rooms - 1) for j in range(rooms)]
    order = rng.permutation(len(walls))
    parent = list(range(rooms * rooms))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for w_i in order:
        (i0, j0), (i1, j1) = walls[w_i]
        a, b = find(i0 * rooms + j0), find(i1 * rooms + j1)
        if a != b or rng.random() < extra_doors:
            parent[a] = b
            off = int(rng.integers(room))
            if i0 == i1:  # door in the vertical wall between (i0, j0) and (i0, j1)
                grid[i0 * step + off, j1 * step - 1] = False
            else:
                grid[i1 * step - 1, j0 * step + off] = False
    return grid_to_layout(grid)


def block_layout(seed: int, size: int = 20, blocks: int = 10) -> tuple[str, ...]:
    """A `size` x `size` map with `blocks` 2x2 obstacle blocks on the even-aligned 2x2 grid
    (so every coarse STC cell is wholly free or wholly blocked), placed at random (seeded)
    until the free cells are connected."""
    rng = np.random.default_rng(seed)
    half = size // 2
    for _ in range(1000):
        coarse = np.zeros(half * half, dtype=bool)
        coarse[rng.choice(half * half, size=blocks, replace=False)] = True
        grid = np.kron(coarse.reshape(half, half), np.ones((2, 2), dtype=bool))
        if ndimage.label(~grid)[1] == 1:
            return grid_to_layout(grid)
    raise RuntimeError(f"no connected {size}x{size} map with {blocks} blocks for seed {seed}")
