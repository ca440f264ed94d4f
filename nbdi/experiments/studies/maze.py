"""The maze experiment of docs/results/maze/maze.md: NBDI vs SPiRL vs flat SAC on the unseen 40x40 and
30x30 mazes (configs/maze_results.yaml: 200 demonstration episodes, 100k env steps, 3 seeds), the
SPiRL and NBDI agents continued to 300k, two more seeds at 300k on the 40x40 maze, and the
equal-update-budget check on the 30x30 maze.

Parts, in the order they depend on each other: ``results`` (about 2 hours on 2 cores), ``longer``
and ``longer30`` (60-75 minutes each), ``more-seeds`` (about 50 minutes, after ``longer``),
``equal-updates`` (about 30 minutes). Every command resumes: rerun the study after a stop."""

from __future__ import annotations

import shutil
from pathlib import Path

from ..study import Part, Study, StudyContext

RESULTS = "maze_results"  # runs/maze_results: the pipeline's folder



def results(ctx: StudyContext) -> None:
    ctx.pipeline("maze_results.yaml")
    # the 30x30 maze, 3 seeds, with the same data, novelty module and skills (reused)
    ctx.pipeline("maze_results.yaml", "envs=[nbdi/Maze30-v0]")
    rl = ctx.run_path(RESULTS, "rl")
    ctx.nbdi("behaviour", rl / "spirl_maze40_v0_s0", rl / "nbdi_maze40_v0_s0", "--episodes", 100,
             "--out", ctx.run_path(RESULTS, "behaviour"), threads=None)
    ctx.publish_report(ctx.run_path(RESULTS, "report"), "results/maze/maze")
    ctx.publish(ctx.run_path(RESULTS, "behaviour", "behaviour.png"), "results/maze/maze40_behaviour.png")


def _continue_runs(ctx: StudyContext, maze: int, name: str, seeds: tuple[int, ...], steps: int = 300_000,
                   copy_from_results: bool = True) -> Path:
    """SPiRL's and NBDI's agents of ``results`` on ``maze``, continued (or, for new seeds, started
    with the seed-0 run's settings) to ``steps`` env steps in ``runs/NAME/rl``, 2 at a time."""
    out = ctx.run_path(name)
    commands = []
    for method in ("spirl", "nbdi"):
        for seed in seeds:
            run = out / "rl" / f"{method}_maze{maze}_v0_s{seed}"
            src = ctx.run_path(RESULTS, "rl", run.name)
            if copy_from_results and not run.exists():
                if not src.exists():
                    raise ValueError(f"{src}: not found; run `nbdi study maze --only results` first")
                shutil.copytree(src, run)
            seed0 = out / "rl" / f"{method}_maze{maze}_v0_s0"  # new seeds: the seed-0 run's settings
            config = (run if copy_from_results else seed0) / "config.yaml"
            commands.append((["rl", "--env", f"nbdi/Maze{maze}-v0", "--method", method, "--seed", seed,
                              "--skills", ctx.run_path(RESULTS, f"skills_{method}"), "--config", config,
                              "--steps", steps, "--out", run, "--resume"],
                             out / "logs" / f"{method}_s{seed}.log"))
    ctx.nbdi_each(commands, parallel=2)
    return out


def longer(ctx: StudyContext, maze: int = 40, name: str = "maze_longer") -> None:
    out = _continue_runs(ctx, maze, name, (0, 1, 2))
    runs = sorted((out / "rl").glob(f"*_maze{maze}_v0_s[012]"))
    ctx.nbdi("report", *runs, "--out", out / "report", threads=None)
    ctx.nbdi("behaviour", *runs, "--episodes", 40, "--envs", 8, "--out", out / "behaviour_sampled", threads=None)
    ctx.publish_report(out / "report", f"results/maze/{name}", curves_prefix="longer_")


def longer30(ctx: StudyContext) -> None:
    longer(ctx, maze=30, name="maze30_longer")


def more_seeds(ctx: StudyContext) -> None:
    out = _continue_runs(ctx, 40, "maze_longer", (3, 4), copy_from_results=False)
    runs = sorted((out / "rl").glob("*_maze40_v0_s*"))
    ctx.nbdi("report", *runs, "--out", out / "report5", threads=None)
    ctx.nbdi("behaviour", *runs, "--episodes", 40, "--envs", 8, "--out", out / "behaviour_sampled5", threads=None)
    ctx.publish_report(out / "report5", "maze/maze_5seeds", curves_prefix="5seeds_")


def equal_updates(ctx: StudyContext) -> dict:
    """NBDI on the 30x30 maze with 2 gradient updates per skill transition: about as many SAC
    updates per env step as SPiRL's 10-step skills get (NBDI's executed skills average ~20 there)."""
    src, out = ctx.run_path(RESULTS), ctx.run_path("maze_equal_updates")
    commands = [(["rl", "--env", "nbdi/Maze30-v0", "--method", "nbdi", "--seed", seed, "--skills", src / "skills_nbdi",
                  "--config", src / "configs" / "rl_nbdi_maze30_v0_s0.yaml", "--set", "updates_per_choice=2.0",
                  "--out", out / f"nbdi_maze30_v0_s{seed}", "--resume"], out / "logs" / f"nbdi_s{seed}.log")
                for seed in (0, 1, 2)]
    ctx.nbdi_each(commands, parallel=2)
    return ctx.nbdi("report", *(c[0][-2] for c in commands), "--out", out / "report", threads=None)


STUDY = Study(
    name="maze", question="does NBDI beat SPiRL and flat SAC on the unseen 40x40 and 30x30 mazes?",
    budget="about 6 hours on 2 cores",
    parts=(Part("results", "docs/results/maze/maze_results.md, its curves and behaviour picture (100k, 3 seeds)",
                results),
           Part("longer", "docs/results/maze/maze_longer_*: SPiRL and NBDI to 300k on the 40x40 maze", longer),
           Part("longer30", "docs/results/maze/maze30_longer_*: the same on the 30x30 maze", longer30),
           Part("more-seeds", "docs/results/maze/maze_5seeds_*: seeds 3 and 4 at 300k (5 seeds)", more_seeds),
           Part("equal-updates", "NBDI with SPiRL's update budget on the 30x30 maze (printed report)",
                equal_updates)))
