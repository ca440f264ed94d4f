"""Which termination head learns the decision points (docs/skills.md, "Which termination head"):
per environment, the data, novelty module and labels of its results config and NBDI's skill model
at the results' budget with the default head (its own phase after the epochs,
``configs/termination_ENV.yaml``); then the labels' ceiling and every candidate head of
:mod:`nbdi.analysis.termination_heads` trained on that model's frozen inputs, and the fit's head in
closed loop (``nbdi skills probe``, the prior's z, 64 episodes on the env's downstream task).

  nbdi study termination --only maze      # about 15 minutes on 2 cores (the skill fit is most of it)

Each part writes ``docs/results/termination/heads_ENV.md`` (the table) and its record
``heads_ENV.json``; ``docs/results/termination.json`` gathers the per-env figures: ``f1`` (the
fit's head, held-out, posterior z), ``ceiling_f1``, ``fire_rate_ratio`` (closed loop / the data's
decision points), ``short_share_excess`` (points of executed skills of <= 5 steps above the
labelled skills' share) and ``mse_ratio`` (null: the separate head's loss reaches the head alone,
so the decoder trains as it would without it, tested in tests/test_skills.py).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import torch

from ...analysis.termination_heads import compare_heads, heads_table
from ...checkpoints import load_checkpoint
from ...config import load_config
from ...data import load_dataset
from ...io import atomic_path, finite_or_none
from ...novelty.io import read_labels
from ...seeding import derive_seed
from ...skills.data import SkillData
from ...skills.termination import Z_SOURCES, retrain_head
from ...skills.train import LoadedSkills, SkillFitConfig, held_out_figures, split_segments
from ..study import Part, Study, StudyContext

# env: the downstream task its closed-loop probe runs on
ENVS = {"maze": "nbdi/Maze40-v0", "stacking": "nbdi/StackingSparse-v0", "kitchen": "nbdi/KitchenMKBL-v0"}
PROBE_EPISODES = 64
# the head's phase is one draw of a fresh head: its spread over draws, per env (a stacking probe
# of 64 episodes of 1,000 steps takes minutes)
PHASE_SEEDS = {"maze": (0, 1, 2), "stacking": (0,), "kitchen": (0,)}


def closed_loop(ctx: StudyContext, run: Path, env_id: str, skills: str = "skills_nbdi") -> dict:
    """The head of ``run/skills`` with the prior's z on the downstream task, against its labelled data."""
    probe = run / f"probe_{skills}"
    made = probe / "probe.json"
    # a probe newer than the model it probed is reused (a rerun of the part probes only what changed)
    if not made.exists() or made.stat().st_mtime < (run / skills / "checkpoints" / "best.pt").stat().st_mtime:
        ctx.nbdi("skills", "probe", "--skills", run / skills, "--env", env_id, "--episodes", PROBE_EPISODES,
                 "--out", probe, threads=None)
    res = json.loads((probe / "probe.json").read_text())
    lengths = read_labels(run / "novelty" / "labels.h5").skill_length
    rate = res["labelled_data"]["decision_point_fraction"]
    short_labelled = float((np.asarray(lengths) <= 5).mean())
    return {"termination_rate": res["termination_rate"], "data_rate": rate,
            "fire_rate_ratio": res["termination_rate"] / rate, "short_share": res["skill_len_1_5"],
            "short_share_labelled": short_labelled,
            "short_share_excess": 100 * (res["skill_len_1_5"] - short_labelled),
            "skill_len_mean": res["skill_len_mean"], "success": res["success"], "episodes": res["episodes"]}


def phase_variants(ctx: StudyContext, run: Path, env_id: str, seeds: tuple[int, ...]) -> list[dict]:
    """The head's own phase under each z source (nbdi.skills.termination.Z_SOURCES) on copies of the
    fit, each probed in closed loop: the held-out figures and the closed-loop rate of each."""
    cfg = load_config(SkillFitConfig, run / "skills_nbdi" / "config.yaml")
    ds = load_dataset(cfg.data)
    rows = []
    for z, seed in ((z, s) for z in Z_SOURCES for s in seeds):
        name = f"skills_nbdi_phase_{z}_s{seed}"
        dst = run / name
        if not (dst / "checkpoints" / "best.pt").exists():
            ctx.echo(f"  the head's phase under {z} z, seed {seed}")
            shutil.rmtree(dst, ignore_errors=True)
            shutil.copytree(run / "skills_nbdi", dst)
            sk = LoadedSkills.load(dst, calibrated=False)
            data = SkillData(ds, normaliser=sk.normaliser, use_images=sk.uses_images, frame_stack=sk.frame_stack)
            train_seg, val_seg = split_segments(cfg, ds, sk.horizon, np.asarray(sk.meta["train_episodes"]))
            retrain_head(sk.model, data, train_seg, sk.horizon, steps=cfg.termination_steps,
                         segments=cfg.termination_segments, z=z,
                         seed=derive_seed(cfg.seed + seed, "termination-head"))
            val = held_out_figures(sk.model, data, val_seg, sk.horizon)
            (dst / "held_out.json").write_text(json.dumps(finite_or_none(val)))
            ck = load_checkpoint(dst / "checkpoints" / "best.pt")
            with atomic_path(dst / "checkpoints" / "best.pt", suffix=".pt") as tmp:
                torch.save({**ck, "model": sk.model.state_dict()}, tmp)
        val = json.loads((dst / "held_out.json").read_text())
        held_out = {k: val.get(f"termination_{k}") for k in ("precision", "recall", "f1")}
        rows.append({"z": z, "seed": seed, "held_out": held_out, "closed_loop": closed_loop(ctx, run, env_id, name)})
    ds.close()
    return rows


def heads(ctx: StudyContext, env: str) -> dict:
    ctx.pipeline(f"termination_{env}.yaml", only=("skills_*",))
    run = ctx.run_path("termination", env)
    res = compare_heads(run / "skills_nbdi", run / "novelty", echo=ctx.echo)
    res["closed_loop"] = loop = closed_loop(ctx, run, ENVS[env])
    res["phase_variants"] = variants = phase_variants(ctx, run, ENVS[env], PHASE_SEEDS[env])
    page = (f"# Termination heads on the {env} data\n\n"
            f"Generated by `nbdi study termination --only {env}` (configs/termination_{env}.yaml; "
            f"nbdi/analysis/termination_heads.py).\n\n" + heads_table(res) +
            f"\nThe fit's head in closed loop ({loop['episodes']} episodes of {ENVS[env]}, z from the prior, "
            f"p > 0.5): fires at {100 * loop['termination_rate']:.2f} % of the steps (the data's decision points: "
            f"{100 * loop['data_rate']:.2f} %, ratio {loop['fire_rate_ratio']:.2f}); executed skills of <= 5 steps "
            f"{100 * loop['short_share']:.1f} % (labelled skills: {100 * loop['short_share_labelled']:.1f} %); "
            f"mean length {loop['skill_len_mean']:.1f}; success {loop['success']:.3f}.\n\n"
            "The head's own phase under each z (copies of the fit; seed s draws the head "
            "of pipeline seed s, seed 0 is the fit's own), held out and in closed loop:\n\n"
            "| z of the phase | seed | held-out P / R / F1 (posterior z) | closed loop: fires | skills <= 5 steps | "
            "success |\n|---|---|---|---|---|---|\n" +
            "".join(f"| {v['z']} | {v['seed']} | {v['held_out']['precision']:.2f} / {v['held_out']['recall']:.2f} / "
                    f"{v['held_out']['f1']:.2f} | {100 * v['closed_loop']['termination_rate']:.2f} % | "
                    f"{100 * v['closed_loop']['short_share']:.1f} % | {v['closed_loop']['success']:.3f} |\n"
                    for v in variants))
    ctx.write_page(f"results/termination/heads_{env}.md", page)
    ctx.write_page(f"results/termination/heads_{env}.json", json.dumps(finite_or_none(res), indent=2) + "\n")
    _gather(ctx)
    return {"env": env, "ceiling_f1": res.get("ceiling", {}).get("f1"), "fire_rate_ratio": loop["fire_rate_ratio"]}


def _gather(ctx: StudyContext) -> None:
    """docs/results/termination.json: per env, the default head's figures beside the ceiling: the
    phase under the fit config's default z, the draw of pipeline seed 0 (the head a fit with the
    default trains)."""
    default_z, out = SkillFitConfig().termination_z, {}
    for env in ENVS:
        path = ctx.doc_path("results", "termination", f"heads_{env}.json")
        if not path.exists():
            continue
        res = json.loads(path.read_text())
        head = next(v for v in res["phase_variants"] if v["z"] == default_z and v["seed"] == 0)
        loop = head["closed_loop"]
        out[env] = {"f1": head["held_out"]["f1"], "ceiling_f1": (res.get("ceiling") or {}).get("f1"),
                    "mse_ratio": None, "fire_rate_ratio": loop.get("fire_rate_ratio"),
                    "short_share_excess": loop.get("short_share_excess"),
                    "head": f"the head's own phase, {default_z} z"}
    ctx.write_page("results/termination.json", json.dumps(out, indent=2) + "\n")


STUDY = Study(
    name="termination", question="which termination head learns the decision points, against the labels' ceiling?",
    budget="about 15 minutes per environment on 2 cores",
    parts=tuple(Part(env, f"docs/results/termination/heads_{env}.md and .json", lambda ctx, e=env: heads(ctx, e))
                for env in ENVS))
