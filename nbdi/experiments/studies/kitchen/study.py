"""The kitchen experiment of docs/results/kitchen/kitchen.md: 600 expert episodes, NBDI vs SPiRL vs flat SAC
on nbdi/KitchenMKBL-v0 (configs/kitchen_results.yaml: 200k env steps per skill agent, 150k flat,
3 seeds), the priors' closed-loop probes and the kitchen pictures; the same at 500k
(configs/kitchen_500k.yaml); the decoders' action-gain calibration; NBDI's and NoTermDistr's
skill end held back for 5 steps; and the equivalence ladder of docs/skills.md.

The modules beside this one are the readings these parts make, each also a command of its own
(``python -m nbdi.experiments.studies.kitchen.NAME --help``): ``probes``, ``diagnostics``,
``calibration``, ``minlen``, ``critic_probe`` (pages), ``closed_loop`` and ``subtask_replay`` (a
skill model replaying its held-out demonstrations' own skills from the live state),
``tool_features`` and ``hold_actions`` (datasets with a 60-d state, or the arm's holding term
taken out of the actions), ``ladder`` (docs/skills.md's table). Every part resumes: rerun it after
a stop."""

from __future__ import annotations

import shutil
from pathlib import Path

from ....io import write_json_atomic, write_text_atomic
from ...report import write_report
from ...study import Part, Study, StudyContext, printed
from . import calibration, closed_loop, critic_probe, diagnostics, ladder, minlen, probes, subtask_replay

ENV = "nbdi/KitchenMKBL-v0"
RESULTS = "kitchen_results"



def results(ctx: StudyContext) -> None:
    ctx.pipeline("kitchen_results.yaml")
    out = ctx.run_path(RESULTS)
    for method in ("nbdi", "spirl"):  # each prior alone in closed loop, sampled z and mean z, 64 episodes
        for z in ("sample", "mean"):
            probe = out / f"probe_{method}_{z}"
            if not (probe / "probe.json").exists():
                ctx.nbdi("skills", "probe", "--skills", out / f"skills_{method}", "--env", ENV, "--episodes", 64,
                         "--z", z, "--out", probe)
    ctx.write_page("results/kitchen/kitchen_probes.md", printed(probes.main, [str(out)]))
    ctx.write_page("results/kitchen/kitchen_diagnostics.md", printed(diagnostics.main, [str(out / "rl")]))
    ctx.nbdi("kitchen", "timeline", "--data", out / "data.h5", "--labels", out / "novelty" / "labels.h5",
             "--out", ctx.doc_path("figures", "kitchen_timeline.png"), "--episodes", 4, threads=None)
    ctx.nbdi("kitchen", "filmstrip", "--out", ctx.doc_path("figures", "kitchen_filmstrip.png"), threads=None)
    ctx.publish_report(out / "report", "kitchen/kitchen")


def results_500k(ctx: StudyContext) -> None:
    """The same at 500k env steps per skill agent (flat SAC at 150k, as at 200k); less where 200k run
    folders with their replay buffers are copied into runs/kitchen_500k/rl first (they resume)."""
    ctx.pipeline("kitchen_500k.yaml")
    out = ctx.run_path("kitchen_500k")
    ctx.write_page("results/kitchen/kitchen_500k_diagnostics.md", printed(diagnostics.main, [str(out / "rl")]))
    ctx.publish_report(out / "report", "kitchen/kitchen_500k", curves_prefix="500k_")


CALIBRATED = {"spirl10": (RESULTS, "skills_spirl"), "nbdi10": (RESULTS, "skills_nbdi"),
              "spirl30": ("kitchen_long", "skills_spirl")}  # kitchen_long: SPiRL's model trained on to 30 epochs


def calibration_part(ctx: StudyContext) -> None:
    """Each skill model with and without its decoder's action gain (`nbdi skills calibrate`): the
    gains, the prior alone in closed loop (raw and calibrated, the same probe episodes) and the
    calibrated decoders replaying their held-out demonstrations (copies in runs/calib)."""
    out = ctx.run_path("calib")
    for name, (root, skills) in CALIBRATED.items():
        model, src = out / name, ctx.run_path(root, skills)
        if not (model / "checkpoints" / "best.pt").exists():  # a copy: the source runs stay uncalibrated
            (model / "checkpoints").mkdir(parents=True, exist_ok=True)
            shutil.copy(src / "config.yaml", model / "config.yaml")
            shutil.copy(src / "checkpoints" / "best.pt", model / "checkpoints" / "best.pt")
        ctx.nbdi("skills", "calibrate", model, "--remove")
        for kind in ("raw", "cal"):
            if kind == "cal":
                write_json_atomic(out / f"calibration_{name}.json", ctx.nbdi("skills", "calibrate", model))
            probe = out / f"probe_{name}_{kind}"
            if not (probe / "probe.json").exists():
                ctx.nbdi("skills", "probe", "--skills", model, "--env", ENV, "--episodes", 64, "--z", "sample",
                         "--out", probe, threads=2)
    for name in ("spirl30", "nbdi10"):
        for reading, module in (("closed_loop", closed_loop), ("subtask", subtask_replay)):
            text = out / f"{reading}_{name}.txt"
            if not text.exists() or not text.stat().st_size:
                write_text_atomic(text, printed(module.main, [str(out / name), "--episodes", "16"]))
    ctx.write_page("results/kitchen/kitchen_calibration.md", printed(calibration.main, [str(out)]))


def _agents(ctx: StudyContext, out: Path, agents: list[tuple[str, int, list[str]]], extra: list[str]) -> None:
    """`nbdi rl` agents ``(method, seed, skills arguments)`` with the results' configs plus ``extra``,
    into ``out/METHOD_m5_sSEED``, two at a time."""
    root = ctx.run_path(RESULTS)
    commands = []
    for method, seed, skills in agents:
        run = out / f"{method}_m5_s{seed}"
        commands.append((["rl", "--env", ENV, "--method", method, "--seed", seed, *skills,
                          "--config", root / "configs" / f"rl_{method}_kitchenmkbl_v0_s{seed}.yaml", *extra,
                          "--out", run, *(["--resume"] if (run / "config.yaml").exists() else [])],
                         out / f"{method}_m5_s{seed}.log"))
    ctx.nbdi_each(commands, parallel=2)


def minlen_part(ctx: StudyContext) -> None:
    """NBDI's agents with the termination head held back for a skill's first 5 steps, 3 seeds at 200k."""
    root, out = ctx.run_path(RESULTS), ctx.run_path("kitchen_minlen")
    _agents(ctx, out, [("nbdi", s, ["--skills", str(root / "skills_nbdi")]) for s in (0, 1, 2)],
            ["--set", "min_skill_length=5", "--set", "keep_replay=true"])
    page = printed(minlen.main, [f"NBDI={root}/rl/nbdi_*", f"NBDI, min_skill_length 5={out}/nbdi_m5_s*",
                                 f"SPiRL={root}/rl/spirl_*"])
    page += printed(critic_probe.main, [str(out / "nbdi_m5_s0"), str(root / "skills_nbdi"),
                                        str(out / "nbdi_m5_s0" / "checkpoints" / "replay_200000.npz")])
    ctx.write_page("results/kitchen/kitchen_minlen.md", page)


def minlen_500k(ctx: StudyContext) -> None:
    """The min_skill_length 5 runs continued to 500k (evaluations every 50k), against the 500k runs."""
    out = ctx.run_path("kitchen_minlen_500k")
    commands = []
    for seed in (0, 1, 2):
        run = out / f"nbdi_m5_s{seed}"
        if not run.exists():
            shutil.copytree(ctx.run_path("kitchen_minlen", f"nbdi_m5_s{seed}"), run)
        commands.append((["rl", "--out", run, "--resume", "--steps", 500000, "--set", "eval_interval=50000",
                          "--set", "checkpoint_interval=50000"], run / "resume500k.log"))
    ctx.nbdi_each(commands, parallel=3)
    k500 = ctx.run_path("kitchen_500k", "rl")
    ctx.write_page("results/kitchen/kitchen_minlen_500k.md", printed(minlen.main, [
        f"NBDI={k500}/nbdi_*", f"NBDI, min_skill_length 5={out}/nbdi_m5_s*", f"SPiRL={k500}/spirl_*"]))
    runs = sorted(k500.glob("*")) + sorted(out.glob("nbdi_m5_s[0-9]"))
    write_report(runs, out / "report", {str(r): "NBDI, min_skill_length 5" for r in runs if "nbdi_m5" in r.name})
    ctx.publish(out / "report" / "results.md", "kitchen/kitchen_minlen_500k_results.md")
    for curve in sorted((out / "report").glob("curves_*.png")):
        ctx.publish(curve, f"results/kitchen/500k_m5_{curve.name}")


def notermdistr_minlen(ctx: StudyContext) -> None:
    """The kitchen grid's NoTermDistr agents with the run-time novelty rule held back for 5 steps, and
    NBDI's with its head held back as long, 3 seeds each at 200k (the grid's skills, configs, seeds)."""
    root, out = ctx.run_path(RESULTS), ctx.run_path("kitchen_notermdistr_minlen")
    notermdistr = ["--skills", str(root / "skills_spirl_h30"), "--novelty", str(root / "novelty"),
                   "--labels", str(root / "novelty" / "labels.h5")]
    agents = [("nbdi-notermdistr", s, notermdistr) for s in (0, 1, 2)]
    agents += [("nbdi", s, ["--skills", str(root / "skills_nbdi")]) for s in (0, 1, 2)]
    _agents(ctx, out, agents, ["--set", "min_skill_length=5"])
    head = ("## NoTermDistr and NBDI on the kitchen, the skill end held back for 5 steps\n\n"
            "`nbdi study kitchen --only notermdistr-minlen`: 3 seeds per method at 200k env steps on\n"
            "nbdi/KitchenMKBL-v0 (runs/kitchen_results' skill models and configs plus `min_skill_length=5`),\n"
            "mean +- 95 % CI over the seeds, return = subtasks solved of 4. Readings:\n"
            "[baselines_kitchen_reading.md](baselines_kitchen_reading.md), \"The kitchen's NoTermDistr\".\n\n")
    ctx.write_page("results/kitchen/kitchen_notermdistr_minlen.md", head + printed(minlen.main, [
        "--ci", f"NoTermDistr={root}/rl/nbdi-notermdistr_*",
        f"NoTermDistr, min_skill_length 5={out}/nbdi-notermdistr_m5_s*",
        f"NBDI={root}/rl/nbdi_kitchenmkbl_v0_s*", f"NBDI, min_skill_length 5={out}/nbdi_m5_s*",
        f"SPiRL (H = 10)={root}/rl/spirl_kitchenmkbl_v0_s*"]))


def ladder_part(ctx: StudyContext) -> None:
    """docs/skills.md's equivalence ladder: 200 demonstrations, 2 seeds per rung (its table in
    runs/kitchen_ladder/ladder.md)."""
    out = ctx.run_path("kitchen_ladder")
    table = printed(ladder.main, ["--episodes", "200", "--seeds", "0,1", "--out", str(out)])
    write_text_atomic(out / "ladder.md", table)


STUDY = Study(
    name="kitchen",
    question="does NBDI beat SPiRL and flat SAC on the kitchen's four subtasks, and what limits both?",
    budget="about 12 hours on 2 cores (in parts)",
    parts=(Part("results", "docs/results/kitchen/kitchen_results.md, probes, diagnostics, pictures (200k, 3 seeds)",
                results),
           Part("500k", "docs/results/kitchen/kitchen_500k_*: the skill agents at 500k env steps", results_500k),
           Part("calibration", "docs/results/kitchen/kitchen_calibration.md: the decoders' action gain",
                calibration_part),
           Part("minlen", "docs/results/kitchen/kitchen_minlen.md: NBDI's head held back 5 steps, and the critic probe",
                minlen_part),
           Part("minlen-500k", "docs/results/kitchen/kitchen_minlen_500k*: the same to 500k", minlen_500k),
           Part("notermdistr-minlen", "docs/results/kitchen/kitchen_notermdistr_minlen.md: NoTermDistr's rule held "
                "back",
                notermdistr_minlen),
           Part("ladder", "the equivalence ladder of docs/skills.md (runs/kitchen_ladder/ladder.md)", ladder_part)))
