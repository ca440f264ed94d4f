"""Heatmaps over grid layouts in the paper's style: walls black, each free cell coloured by the
percentile of its value within the map (so maps on different scales compare by rank), cells
where the measure is undefined light grey, start and goals lettered."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from ..io import atomic_path

if TYPE_CHECKING:
    from matplotlib.axes import Axes

WALL = (0.0, 0.0, 0.0)
UNDEFINED = (0.85, 0.85, 0.85)


def percentile_ranks(values: np.ndarray) -> np.ndarray:
    """Percentile (0-100) of each finite value among the finite values (ties share their mean
    rank); NaN stays NaN."""
    out = np.full(values.shape, np.nan)
    finite = np.isfinite(values)
    v = values[finite]
    if v.size == 0:
        return out
    if v.size == 1:
        out[finite] = 100.0
        return out
    order = np.argsort(v, kind="mergesort")
    ranks = np.empty(v.size)
    ranks[order] = np.arange(v.size)
    # average ranks over ties
    uniq, inverse = np.unique(v, return_inverse=True)
    mean_rank = np.bincount(inverse, weights=ranks) / np.bincount(inverse)
    out[finite] = 100.0 * mean_rank[inverse] / (v.size - 1)
    return out


def draw_map(ax: Axes, layout_rows: Sequence[str], values: np.ndarray, title: str, cmap: str = "YlOrRd") -> None:
    import matplotlib.pyplot as plt

    h, w = len(layout_rows), len(layout_rows[0])
    grid = np.array([list(r) for r in layout_rows])
    pct = percentile_ranks(np.where(grid.ravel() == "#", np.nan, values.ravel().astype(float))).reshape(h, w)
    colours = plt.get_cmap(cmap)(np.nan_to_num(pct) / 100.0)[..., :3]
    colours[~np.isfinite(pct)] = UNDEFINED
    colours[grid == "#"] = WALL
    im = ax.imshow(colours, interpolation="nearest")
    for ch in ("S", "G"):
        for r, c in zip(*np.nonzero(grid == ch)):
            ax.text(c, r, ch, ha="center", va="center", fontsize=max(5, 90 // max(h, w)),
                    color="deepskyblue", fontweight="bold")
    ax.set_title(title, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    return im


def save_panels(path: str | Path, layout_rows: Sequence[str], maps: Mapping[str, np.ndarray],
                suptitle: str = "", cmap: str = "YlOrRd") -> Path:
    """One row of heatmaps, one per entry of ``maps`` (title -> flat values), with a shared
    percentile colour bar; written atomically as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    n = len(maps)
    fig, axes = plt.subplots(1, n, figsize=(2.8 * n + 0.8, 3.1), squeeze=False)
    for ax, (title, values) in zip(axes[0], maps.items()):
        draw_map(ax, layout_rows, np.asarray(values), title, cmap)
    sm = ScalarMappable(norm=Normalize(0, 100), cmap=cmap)
    cbar = fig.colorbar(sm, ax=axes[0].tolist(), fraction=0.025, pad=0.02)
    cbar.set_label("percentile within map", fontsize=8)
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=130, bbox_inches="tight", format="png")
    plt.close(fig)
    return Path(path)
