"""Small plotting helpers shared by the stages (matplotlib, Agg, atomic PNG writes)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def plot_curves(path: str | Path, x: Sequence[float], curves: Mapping[str, Sequence[float]], *,
                xlabel: str = "", ylabel: str = "", title: str = "", logy: bool = False) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    drawn = 0
    for name, y in curves.items():
        y = np.asarray(y, dtype=float)
        if np.isfinite(y).any():
            ax.plot(x, y, label=name)
            drawn += 1
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if drawn:
        ax.legend(fontsize=8)
    else:  # e.g. no episode finished yet: say so instead of an empty frame
        ax.text(0.5, 0.5, "no values yet", transform=ax.transAxes, ha="center", va="center", color="grey")
    ax.grid(alpha=0.3)
    return save_figure(fig, path, dpi=110)


def save_figure(fig: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Write ``fig`` as a PNG atomically (temporary file, then rename) and close it."""
    import matplotlib.pyplot as plt

    from .io import atomic_path

    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format="png")
    plt.close(fig)
    return Path(path)
