"""The block-stacking experiment of docs/results/stacking/stacking.md: 1,000 expert episodes with action
noise 0.3 (configs/stacking_results.yaml), NBDI vs SPiRL vs flat SAC on nbdi/StackingSparse-v0 at
100k env steps per agent, 3 seeds; each prior alone in closed loop (sampled and mean z, 64
episodes) and the decision-point picture. About 7 hours on 2 cores; every stage resumes."""

from __future__ import annotations

import json

from ...io import write_text_atomic
from ..study import Part, Study, StudyContext, printed
from . import stacking_closed_loop

OUT = "stacking_results"
ENV = "nbdi/StackingSparse-v0"


def results(ctx: StudyContext) -> None:
    ctx.pipeline("stacking_results.yaml")
    ctx.publish_report(ctx.run_path(OUT, "report"), "results/stacking/stacking")


def probes(ctx: StudyContext) -> dict:
    """Each prior alone in closed loop, before any RL (`nbdi skills probe`)."""
    found = {}
    for method in ("nbdi", "spirl"):
        for z in ("sample", "mean"):
            out = ctx.run_path(OUT, f"probe_{method}_{z}")
            if not (out / "probe.json").exists():
                ctx.nbdi("skills", "probe", "--skills", ctx.run_path(OUT, f"skills_{method}"), "--env", ENV,
                         "--episodes", 64, "--z", z, "--out", out)
            found[f"{method}_{z}"] = json.loads((out / "probe.json").read_text())
    return {k: {m: v.get(m) for m in ("score", "success", "skill_len_mean") if m in v} for k, v in found.items()}


def decisions(ctx: StudyContext) -> dict:
    out = ctx.run_path(OUT)
    return ctx.nbdi("stacking", "decisions", "--data", out / "data.h5", "--labels", out / "novelty" / "labels.h5",
                    "--out", ctx.doc_path("figures", "stacking_decisions_noise.png"), "--json", threads=None)


def closed_loop(ctx: StudyContext) -> None:
    """Each skill model replaying its held-out demonstrations' own skills, open and closed loop
    (:mod:`.stacking_closed_loop`; the tables in runs/stacking_results/closed_loop_*.md)."""
    for method in ("spirl", "nbdi"):
        table = printed(stacking_closed_loop.main, [str(ctx.run_path(OUT, f"skills_{method}")), "--episodes", "16"])
        write_text_atomic(ctx.run_path(OUT, f"closed_loop_{method}.md"), table)


STUDY = Study(
    name="stacking", question="does NBDI beat SPiRL and flat SAC at stacking blocks from noisy expert data?",
    budget="about 7 hours on 2 cores",
    parts=(Part("results", "docs/results/stacking/stacking_results.md, skill lengths and curves (100k, 3 seeds)",
                results),
           Part("probes", "each prior alone in closed loop (64 episodes, sampled and mean z)", probes),
           Part("decisions", "docs/figures/stacking_decisions_noise.png: where the labels put decision points",
                decisions),
           Part("closed-loop", "each skill model replaying its held-out demonstrations (docs/stacking.md)",
                closed_loop)))
