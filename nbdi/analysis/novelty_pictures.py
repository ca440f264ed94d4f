"""Pictures of the novelty module (the paper's Figure 2 and maps)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..defaults import DECISION_PERCENTILE

if TYPE_CHECKING:
    from ..data.dataset import TrajectoryDataset
    from ..novelty.train import NoveltyModel


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    from ..io import atomic_path

    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=120, bbox_inches="tight", format="png")
    plt.close(fig)
    return path


def novelty_figures(model: NoveltyModel, ds: TrajectoryDataset, out_dir: str | Path, seed: int = 0) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    chi = model.score(ds, "state_action")
    ok = np.flatnonzero(np.isfinite(chi))
    order = ok[np.argsort(chi[ok])]
    paths = []
    episode = ds.episode_ids()
    step = np.arange(len(chi)) - ds.starts[episode]

    # 1. the three highest- and three lowest-novelty transitions, with the views at s and s'
    picks = list(order[::-1][:3]) + list(order[:3])
    has_img = "images" in ds
    fig, axes = plt.subplots(2 if has_img else 1, 6, figsize=(13, 4.4 if has_img else 2.4), squeeze=False)
    for j, r in enumerate(picks):
        kind = "high" if j < 3 else "low"
        title = f"{kind} #{j % 3 + 1}: chi={chi[r]:.3g}\nep {episode[r]} step {step[r]}"
        if has_img:
            nxt = r + 1 if step[r] + 1 < ds.lengths[episode[r]] else None
            img = np.asarray(ds["images"][r])
            img2 = np.asarray(ds["images"][nxt]) if nxt is not None else np.asarray(ds.final["images"][episode[r]])
            axes[0, j].imshow(img, interpolation="nearest")
            axes[1, j].imshow(img2, interpolation="nearest")
            axes[0, j].set_title(title, fontsize=7)
            axes[1, j].set_title("s'", fontsize=7)
            for a in axes[:, j]:
                a.axis("off")
        else:
            a = np.asarray(ds["actions"][r]).ravel()
            axes[0, j].text(0.5, 0.5, f"{title}\na={np.round(a, 2)}", ha="center", va="center", fontsize=7)
            axes[0, j].axis("off")
    fig.suptitle("highest (left) and lowest (right) state-action novelty transitions", fontsize=9)
    paths.append(_save(fig, out / "extremes.png"))

    # 2. novelty along 25 random trajectories
    rng = np.random.default_rng(seed)
    eps = rng.choice(ds.num_episodes, size=min(25, ds.num_episodes), replace=False)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    thr = float(np.nanpercentile(chi, DECISION_PERCENTILE))
    for e in eps:
        s, n = int(ds.starts[e]), int(ds.lengths[e])
        ax.plot(np.arange(n), chi[s:s + n], lw=0.7, alpha=0.7)
    ax.axhline(thr, color="k", ls="--", lw=0.8, label="97th percentile")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("chi(s, a)")
    ax.set_title(f"state-action novelty along {len(eps)} random trajectories", fontsize=9)
    ax.legend(fontsize=7)
    paths.append(_save(fig, out / "trajectories.png"))

    # 3. novelty over positions (first two observation dimensions), percentile-coloured
    obs = np.asarray(ds["observations"][...])
    pos = np.asarray(ds["positions"][...]) if "positions" in ds else obs[:, :2]
    if pos.ndim == 2 and pos.shape[1] >= 2:
        from .heatmaps import percentile_ranks

        pct = percentile_ranks(chi)
        fig, ax = plt.subplots(figsize=(6, 5.5))
        keep = np.isfinite(pct)
        o = np.argsort(pct[keep])
        sc = ax.scatter(pos[keep][o, 0], pos[keep][o, 1], c=pct[keep][o], s=3, cmap="YlOrRd")
        top = chi >= thr
        ax.scatter(pos[top, 0], pos[top, 1], s=10, facecolors="none", edgecolors="k", lw=0.5,
                   label="decision points (top 3 %)")
        fig.colorbar(sc, ax=ax, label="novelty percentile")
        ax.set_aspect("equal")
        ax.legend(fontsize=7, loc="upper right")
        ax.set_title("state-action novelty over positions", fontsize=9)
        paths.append(_save(fig, out / "positions.png"))

    # 4. nbdi maze data: mean novelty per cell of the most frequent layout
    seeds = [m.get("layout_seed") for m in ds.metadata]
    if any(s is not None for s in seeds):
        from ..envs.maze_layouts import training_maze
        from ..envs.maze_view import xy_to_uv
        from .heatmaps import save_panels

        vals, counts = np.unique([s for s in seeds if s is not None], return_counts=True)
        seed_best = int(vals[np.argmax(counts)])
        layout = training_maze(seed_best)
        rows = np.flatnonzero(np.isin(episode, [e for e, s in enumerate(seeds) if s == seed_best]) & np.isfinite(chi))
        uv = xy_to_uv(obs[rows, :2], layout)
        cells = np.floor(uv[:, 1]).astype(int) * layout.shape[1] + np.floor(uv[:, 0]).astype(int)
        n = layout.shape[0] * layout.shape[1]
        total = np.bincount(cells, weights=chi[rows], minlength=n)
        cnt = np.bincount(cells, minlength=n)
        with np.errstate(invalid="ignore", divide="ignore"):
            cell_mean = np.where(cnt > 0, total / cnt, np.nan)
        paths.append(save_panels(out / "maze_cells.png", layout.rows,
                                 {f"mean chi(s,a) per cell, maze train:{seed_best}": cell_mean}))
    return paths
