"""Whether ending skills at decision points is what helps: NBDI against the controls that hold the
data, the labels and the skill fit equal (``nbdi-fixed``: NBDI's own skills with the head ignored)
or the skill length (SPiRL at NBDI's mean executed length), and SPiRL and flat SAC; 5 pipeline
seeds, each its own skill fits and agents (``seed_scope: skills``).

The headline is fixed before the runs: the sampled policy's evaluations over the second half, NBDI
minus each control paired by seed with its 95 % bootstrap interval (``report/paired.md``), the
final and mean-choice figures beside it.

  nbdi study compare --only maze     # configs/compare_maze.yaml, about 15 hours on 2 cores, resumable

Each part publishes ``docs/results/compare/ENV_results.md``, ``_paired.md``, ``_skill_lengths.md``,
``_results.json`` and the curves.
"""

from __future__ import annotations

from ..study import Part, Study, StudyContext


def compare(ctx: StudyContext, env: str) -> None:
    ctx.pipeline(f"compare_{env}.yaml")
    ctx.publish_report(ctx.run_path(f"compare_{env}", "report"), f"results/compare/{env}", curves_prefix=f"{env}_")


STUDY = Study(
    name="compare", question="is ending skills at decision points what helps (NBDI against nbdi-fixed, "
                             "SPiRL at NBDI's length, SPiRL and SAC, 5 seeds)?",
    budget="about 15 hours per environment on 2 cores",
    parts=(Part("maze", "docs/results/compare/maze_*: the 40x40 maze, 300k env steps, 5 seeds",
                lambda ctx: compare(ctx, "maze")),))
