"""The pictures and numbers of docs/novelty.md: the ICM fit on SPiRL's maze sample (shipped in
shared/data) and on 200 episodes of this project's maze data, its labels at the 97th
percentile and `nbdi novelty show`'s pictures; about 20 minutes (two ICM fits)."""

from __future__ import annotations

from pathlib import Path

from ..study import REPO, Part, Study, StudyContext

SPIRL_SAMPLE = REPO.parent / "shared" / "data" / "spirl_maze_sample"


def _fit_label_show(ctx: StudyContext, data: Path, run: Path, pictures: tuple[str, ...], prefix: str) -> dict:
    ctx.nbdi("novelty", "fit", "--data", data, "--out", run, "--overwrite", threads=None)
    labels = ctx.nbdi("novelty", "label", "--model", run, "--data", data, "--json", threads=None)
    ctx.nbdi("novelty", "show", "--model", run, "--data", data, "--out", run / "show", threads=None)
    for name in pictures:
        ctx.publish(run / "show" / f"{name}.png", f"figures/{prefix}_{name}.png")
    return labels or {}


def spirl_sample(ctx: StudyContext) -> dict:
    if not SPIRL_SAMPLE.exists():
        raise ValueError(f"{SPIRL_SAMPLE}: SPiRL's maze sample is not there (it ships in shared/data)")
    return _fit_label_show(ctx, SPIRL_SAMPLE, ctx.run_path("novelty_spirl"), ("extremes", "trajectories", "positions"),
                           "novelty_spirl")


def maze200(ctx: StudyContext) -> dict:
    data = ctx.run_path("maze200.h5")
    ctx.nbdi("collect", "maze", "--episodes", 200, "--out", data, "--force", "--json", threads=None)
    return _fit_label_show(ctx, data, ctx.run_path("novelty_maze200"), ("extremes", "positions", "maze_cells"),
                           "novelty_maze200")


STUDY = Study(
    name="novelty-figures", question="where is the ICM's novelty high on maze demonstrations?",
    budget="about 20 minutes",
    parts=(Part("spirl-sample", "docs/figures/novelty_spirl_*.png: the ICM on SPiRL's maze sample", spirl_sample),
           Part("maze200", "docs/figures/novelty_maze200_*.png: the ICM on 200 generated maze episodes", maze200)))
