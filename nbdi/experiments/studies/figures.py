"""The maze pictures of docs/mazes.md: the 30x30 and 40x40 downstream mazes, and one of the random
20x20 training mazes with the demonstrations collected in it (about 20 s)."""

from __future__ import annotations

from ...data import load_dataset
from ..study import Part, Study, StudyContext


def render_mazes(ctx: StudyContext) -> None:
    for maze in ("maze30", "maze40"):
        ctx.nbdi("maze", "render", "--maze", maze, "--out", ctx.doc_path("figures", f"{maze}.png"))


def render_training_maze(ctx: StudyContext) -> None:
    data = ctx.run_path("maze_figure_data.h5")
    ctx.nbdi("collect", "maze", "--episodes", 20, "--seed", 0, "--out", data, "--force")
    ds = load_dataset(data)
    try:
        seed = ds.metadata[0]["layout_seed"]
    finally:
        ds.close()
    ctx.nbdi("maze", "render", "--maze", f"train:{seed}", "--data", data,
             "--out", ctx.doc_path("figures", "maze_train_example.png"))


STUDY = Study(
    name="maze-figures", question="what the mazes look like (docs/figures/maze*.png)", budget="about 20 s",
    parts=(Part("downstream", "docs/figures/maze30.png, maze40.png (and their views)", render_mazes),
           Part("training", "docs/figures/maze_train_example.png: a training maze and its demonstrations",
                render_training_maze)))
