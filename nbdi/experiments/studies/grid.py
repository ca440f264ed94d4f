"""The grid study of docs/grid-study.md (the paper's Figure 3 and its baselines): the ICM's
novelty on the 8x8 grid, and on the 21x21 grid from 100 and from 10,000 trajectories
(`nbdi grid-study`, `nbdi grid-compare`); a few minutes."""

from __future__ import annotations

from ..study import Part, Study, StudyContext

SETTINGS = {"grid8": [], "grid21_100": ["--layout", "grid21", "--trajectories", 100],
            "grid21_10000": ["--layout", "grid21", "--trajectories", 10000]}


def _run(name: str):
    def run(ctx: StudyContext) -> None:
        out = ctx.run_path(name)
        ctx.nbdi("grid-study", *SETTINGS[name], "--out", out, "--overwrite", threads=None)
        for picture in ("figure3", "baselines"):
            ctx.publish(out / "plots" / f"{picture}.png", f"figures/{name}_{picture}.png")
    return run


def compare(ctx: StudyContext) -> None:
    ctx.nbdi("grid-compare", ctx.run_path("grid21_100"), ctx.run_path("grid21_10000"), threads=None)


STUDY = Study(
    name="grid", question="does the ICM's novelty peak at the grid's decision points (Figure 3)?",
    budget="a few minutes",
    parts=(Part("grid8", "docs/figures/grid8_*.png: the 8x8 grid (Figure 3's set-up)", _run("grid8")),
           Part("grid21_100", "docs/figures/grid21_100_*.png: the 21x21 grid, 100 trajectories", _run("grid21_100")),
           Part("grid21_10000", "docs/figures/grid21_10000_*.png: the 21x21 grid, 10,000 trajectories",
                _run("grid21_10000")),
           Part("compare", "the two 21x21 settings side by side (printed)", compare)))
