"""Agent-centred top-down views of a maze, rasterised with vectorised NumPy (no OpenGL).

Positions are in *cell coordinates*: ``u`` along columns, ``v`` along rows, so the cell
``(row, col)`` covers ``[col, col + 1) x [row, row + 1)`` and its centre is ``(col + .5, row + .5)``.
A view of ``size x size`` pixels covers ``fov_cells x fov_cells`` cells centred on the agent,
row 0 at the top (smaller row index, the maze's "north"). Walls, floor and the agent (a disc
drawn at the centre) have distinct colours; outside the map counts as wall. Rendering a batch
of positions is one gather: pixel -> cell index -> colour.
"""

from __future__ import annotations

import numpy as np

from .grid_maze import Layout

WALL_RGB = (178, 128, 76)  # the wall colour of gymnasium-robotics' maze blocks
FLOOR_RGB = (38, 51, 77)
AGENT_RGB = (76, 230, 76)


class MazeViewRenderer:
    def __init__(self, layout: Layout, size: int = 32, fov_cells: float = 5.0,
                 agent_radius_cells: float = 0.25):
        if size < 4 or fov_cells <= 0:
            raise ValueError(f"view size must be >= 4 and fov > 0, got {size}, {fov_cells}")
        self.size, self.fov = int(size), float(fov_cells)
        self.pad = int(np.ceil(fov_cells / 2)) + 1
        walls = ~layout.free
        self.walls = np.pad(walls, self.pad, constant_values=True)
        # pixel-centre offsets from the agent, in cells
        self.offsets = ((np.arange(self.size) + 0.5) / self.size - 0.5) * self.fov
        r2 = self.offsets[:, None] ** 2 + self.offsets[None, :] ** 2
        # at least the 2x2 central pixels, however coarse the view
        self.agent_mask = r2 <= max(agent_radius_cells, 0.75 * self.fov / self.size) ** 2
        lut = np.array([FLOOR_RGB, WALL_RGB], dtype=np.uint8)
        self.lut = lut
        # the padded map in colour, one row per cell: a view is one np.take of flat cell indices
        # (one gather instead of two: wall flags, then colours)
        self.cell_rgb = lut[self.walls.view(np.uint8)].reshape(-1, 3)
        self.wall_codes = self.walls.view(np.uint8).reshape(-1)
        self._padded_offsets = self.offsets + self.pad
        self._agent_pixels = np.flatnonzero(self.agent_mask)
        self._stack_lut: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # k: (colour rows, agent pixel)

    def _cells(self, uv: np.ndarray) -> np.ndarray:
        """``uv (B, 2)`` -> ``(B, S, S)`` flat indices into the padded map."""
        h, w = self.walls.shape
        # floor(uv + offset) + pad, clipped to the map: truncation equals the floor wherever the
        # sum is >= 0, and below 0 both clip to 0
        cols = (uv[:, 0:1] + self._padded_offsets).astype(np.intp)
        rows = (uv[:, 1:2] + self._padded_offsets).astype(np.intp)
        # (np.maximum / np.minimum in place: np.clip's argument handling costs more than the arithmetic here)
        np.minimum(np.maximum(cols, 0, out=cols), w - 1, out=cols)
        np.minimum(np.maximum(rows, 0, out=rows), h - 1, out=rows)
        return (rows * w)[:, :, None] + cols[:, None, :]

    def render(self, uv: np.ndarray) -> np.ndarray:
        """``uv (B, 2)`` or ``(2,)`` cell coordinates -> views ``(B, size, size, 3)`` (or one)."""
        uv = np.asarray(uv, dtype=np.float64)
        single = uv.ndim == 1
        views = np.take(self.cell_rgb, self._cells(uv.reshape(-1, 2)), axis=0)
        views[:, self.agent_mask] = AGENT_RGB
        return views[0] if single else views

    # Stacked views of a batch, for environments stepped together. Every pixel of a frame is
    # floor or wall (its code, 0 or 1) but for the agent's disc, which is the same in every
    # frame. So the stack of k frames is one lookup of the k codes of each pixel in a table of
    # 2**k colour rows: one contiguous gather instead of shifting the older frames along the
    # channels and writing the new one in (strided copies of 3 bytes).
    def codes(self, uv: np.ndarray) -> np.ndarray:
        """``uv (B, 2)`` -> ``(B, size, size)`` uint8: 1 where the pixel shows a wall."""
        return np.take(self.wall_codes, self._cells(np.asarray(uv, dtype=np.float64)))

    def codes_of(self, frame: np.ndarray) -> np.ndarray:
        """The codes of a rendered frame ``(..., size, size, 3)`` (the agent's pixels: any)."""
        return (frame[..., 0] == WALL_RGB[0]).view(np.uint8)

    # The codes of a stack as one index per pixel: bit i is frame i's code (oldest: bit 0).
    # Stepping adds a frame with one shift and one or on bytes (push), instead of rebuilding the
    # index from all k frames.
    @staticmethod
    def stack_index(codes: list[np.ndarray]) -> np.ndarray:
        """Frames' codes, oldest first, each ``(B, S, S)`` -> their stack index (uint8)."""
        index = codes[0].copy()
        for i in range(1, len(codes)):
            index |= codes[i] << i
        return index

    @staticmethod
    def push(index: np.ndarray, codes: np.ndarray, k: int) -> np.ndarray:
        """The index of a ``k``-frame stack after dropping its oldest frame and adding ``codes``."""
        return (index >> 1) | (codes << (k - 1))

    def views_of(self, index: np.ndarray, k: int) -> np.ndarray:
        """A ``k``-frame stack index ``(B, S, S)`` -> views ``(B, S, S, 3k)``."""
        if k not in self._stack_lut:
            rows = [np.concatenate([self.lut[(j >> i) & 1] for i in range(k)]) for j in range(2 ** k)]
            self._stack_lut[k] = (np.array(rows, np.uint8), np.tile(np.array(AGENT_RGB, np.uint8), k))
        lut, agent = self._stack_lut[k]
        views = np.take(lut, index, axis=0)
        # the agent's pixels by flat index (a boolean mask is searched anew at every call)
        views.reshape(len(views), -1, 3 * k)[:, self._agent_pixels] = agent
        return views

    def stack(self, codes: list[np.ndarray]) -> np.ndarray:
        """Frames' codes, oldest first, each ``(B, S, S)`` -> views ``(B, S, S, 3k)``, equal to
        the frames rendered and concatenated on channels."""
        return self.views_of(self.stack_index(codes), len(codes))


def xy_to_uv(xy: np.ndarray, layout: Layout) -> np.ndarray:
    """gymnasium-robotics maze coordinates (centred, y up, 1 unit per cell) -> cell coordinates."""
    xy = np.asarray(xy, dtype=np.float64)
    h, w = layout.shape
    uv = np.empty(xy.shape)  # (filled column by column: np.stack would allocate and copy again)
    np.add(xy[..., 0], w / 2.0, out=uv[..., 0])
    np.subtract(h / 2.0, xy[..., 1], out=uv[..., 1])
    return uv


def uv_to_xy(uv: np.ndarray, layout: Layout) -> np.ndarray:
    uv = np.asarray(uv, dtype=np.float64)
    h, w = layout.shape
    return np.stack([uv[..., 0] - w / 2.0, h / 2.0 - uv[..., 1]], axis=-1)


def cell_centre_xy(cell_rc: np.ndarray, layout: Layout) -> np.ndarray:
    r, c = cell_rc
    return uv_to_xy(np.array([c + 0.5, r + 0.5]), layout)
