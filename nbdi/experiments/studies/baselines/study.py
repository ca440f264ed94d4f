"""The paper's baselines and ablations (docs/results/baselines/baselines.md): every method of the registry
on the 40x40 maze (configs/maze_baselines.yaml: 17 methods x 3 seeds, ~14 hours of a 2-core
machine) and the paper's kitchen subset (configs/kitchen_baselines.yaml, ~14 more agents x 3
seeds), their pages made from records of their runs, and the readings of the maze's policies.

A whole grid is more than one sitting: ``nbdi study baselines --only maze --set 'methods=[nbdi,spirl]'``
runs part of it (the shared stages it needs and the named methods' agents) and adds its runs to
the grid's record (``docs/results/baselines/baselines_maze40_runs.json``), from which the page is made; the
``*-page`` parts remake a page from its record alone, where the run folders are gone. Each part
resumes: rerun it after a stop. On the maze the sweeps share the grid's run folder: their NBDI
and SPiRL runs stop at 100k, and a ``maze`` part naming nbdi or spirl redoes them at the main
comparisons' 300k (the sweeps' page keeps its 100k runs in its own record and reads a longer run
cut at 100k). The modules beside this one make the pages: ``page`` (the comparisons' tables and
curves), ``run_time_novelty``, ``zero_shot``, ``progress`` and ``draws``."""

from __future__ import annotations

from ...study import Part, Study, StudyContext, printed
from . import draws, page, progress, run_time_novelty, zero_shot

MAZE, KITCHEN = "maze_baselines", "kitchen_results"  # the grids' run folders (the kitchen's shares kitchen.md's)
MAIN = ["flat", "criteria", "variable", "ablations"]  # the maze's main comparisons; the sweeps have their page
SWEEP_METHODS = ["nbdi", "nbdi-p90", "nbdi-p95", "nbdi-p99", "spirl", "spirl-fixed-26"]


def _page(ctx: StudyContext, root: str, slug: str, only: list[str] | None, name: str, record: str) -> None:
    record_path = ctx.doc_path("results", "baselines", record)
    if not ctx.run_path(root, "rl").exists() and not record_path.exists():
        raise ValueError(f"{record_path}: no record yet and no runs in {ctx.run_path(root)}: run a part first")
    text = printed(page.main, ctx.run_path(root), slug, only, record_path, pictures=record_path.parent,
                   command=f"nbdi study baselines --only {ctx.part}")
    ctx.write_page(f"results/baselines/{name}", text)


def maze_page(ctx: StudyContext) -> None:
    _page(ctx, MAZE, "maze40", MAIN, "baselines_maze40.md", "baselines_maze40_runs.json")


def maze(ctx: StudyContext) -> None:
    ctx.pipeline("maze_baselines.yaml")
    maze_page(ctx)


def sweeps_page(ctx: StudyContext) -> None:
    _page(ctx, MAZE, "maze40", ["threshold", "fixed"], "baselines_maze40_sweeps.md",
          "baselines_maze40_sweeps_runs.json")


def sweeps(ctx: StudyContext) -> None:
    """NBDI's threshold sweep (percentiles 90, 95, 97, 99; Figure 9a) and SPiRL at H 10 and 26 (the
    paper's avg-fixed length on the maze; Figure 11), 3 seeds each at 100k env steps."""
    budget = "{" + ", ".join(f"{m}: {{steps: 100000}}" for m in SWEEP_METHODS) + "}"
    ctx.pipeline("maze_baselines.yaml", f"methods=[{','.join(SWEEP_METHODS)}]", f"rl_methods={budget}")
    sweeps_page(ctx)


def maze_readings(ctx: StudyContext) -> None:
    """The maze's policies read closely: the ICM at run time, the starting policies before any
    update, the progress toward the goal, and the behaviour picture. Reads the whole grid's runs."""
    root = ctx.run_path(MAZE)
    ctx.write_page("results/baselines/baselines_maze40_run_time_novelty.md",
                   printed(run_time_novelty.main, root, "nbdi/Maze40-v0", 8))
    ctx.write_page("results/baselines/baselines_maze40_zero_shot.md",
                   printed(zero_shot.main, ctx.configs / "maze_baselines.yaml", 32, out=str(root)))
    ctx.write_page("results/baselines/baselines_maze40_progress.md", printed(progress.main, root, 32))
    rl = root / "rl"
    ctx.nbdi("behaviour", *(rl / f"{m}_maze40_v0_s0" for m in ("sac", "sac-novelty", "bc-sac", "nbdi")),
             "--episodes", 16, "--envs", 8, "--out", ctx.run_path("maze_baselines_behaviour"))
    ctx.publish(ctx.run_path("maze_baselines_behaviour", "behaviour.png"),
                "results/baselines/baselines_maze40_behaviour.png")


def kitchen_page(ctx: StudyContext) -> None:
    _page(ctx, KITCHEN, "kitchenmkbl", None, "baselines_kitchenmkbl.md", "baselines_kitchenmkbl_runs.json")


def kitchen(ctx: StudyContext) -> None:
    ctx.pipeline("kitchen_baselines.yaml")
    kitchen_page(ctx)


def kitchen_zero_shot(ctx: StudyContext) -> None:
    overrides = ["methods=[nbdi,spirl,spirl-fixed-25,sac,bc-sac,iql-sac]", "seeds=[0]"]
    ctx.write_page("results/baselines/baselines_kitchenmkbl_zero_shot.md",
                   printed(zero_shot.main, ctx.configs / "kitchen_baselines.yaml", 16, overrides,
                           out=str(ctx.run_path(KITCHEN))))


def nbdi_draws(ctx: StudyContext) -> None:
    page = draws.run(ctx, ctx.run_path(MAZE), ctx.run_path("maze_nbdi_draws"))
    ctx.write_page("results/maze/maze_nbdi_draws.md", page)


STUDY = Study(
    name="baselines", question="how do the paper's baselines and ablations rank on the maze and the kitchen?",
    budget="about 30 hours on 2 cores (in parts)",
    parts=(Part("maze", "the maze grid's runs (--set 'methods=[...]': part of it), docs/results/baselines/"
                "baselines_maze40.md", maze),
           Part("maze-page", "docs/results/baselines/baselines_maze40.md from its record alone", maze_page),
           Part("sweeps", "the threshold and fixed-length sweeps at 100k, docs/results/baselines/"
                "baselines_maze40_sweeps.md", sweeps),
           Part("sweeps-page", "docs/results/baselines/baselines_maze40_sweeps.md from its record alone", sweeps_page),
           Part("maze-readings", "the ICM at run time, starting policies, progress, behaviour (the maze grid's runs)",
                maze_readings),
           Part("kitchen", "the kitchen grid's runs, docs/results/baselines/baselines_kitchenmkbl.md", kitchen),
           Part("kitchen-page", "docs/results/baselines/baselines_kitchenmkbl.md from its record alone", kitchen_page),
           Part("kitchen-zero-shot", "docs/results/baselines/baselines_kitchenmkbl_zero_shot.md: the starting policies",
                kitchen_zero_shot),
           Part("nbdi-draws", "docs/results/maze/maze_nbdi_draws.md: the rl code against the skill model's draw",
                nbdi_draws)))
