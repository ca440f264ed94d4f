"""The pages of the paper's comparisons of baselines and ablations (docs/results/baselines/baselines.md), from
the rl run folders of a baselines pipeline (configs/maze_baselines.yaml,
configs/kitchen_baselines.yaml): one table and one set of curves (mean and 95 % CI over seeds) per
comparison. :func:`main` prints the page; the study ``nbdi study baselines`` writes it.

``only`` (slugs of COMPARISONS) makes only those comparisons' sections, after the labels table: a
comparison whose runs were made apart from the others' (another run of the pipeline, another
machine) gets a page of its own rather than overwriting theirs.

``record_path`` (a JSON file) keeps what the page is made of (each rl run's evaluation rows, the labels' and
skill models' figures) in a small JSON file beside the page, merged with the run folders found
(a run folder replaces its recorded copy unless the copy reached more env steps): the page can
be made again where the run folders are gone, and a later run of the pipeline adds its runs.
Each recorded run keeps the figures of the upstream fits it was made on (its labels' threshold, its
skill model's held-out loss). Where the folder's label stages or skill models differ from the
recorded ones, a warning on stderr names them: the two sets of runs were made on different upstream
fits (another machine type: docs/results/baselines/baselines.md). The record's tables keep a recorded fit
while a recorded run was made on it, and the page lists the runs made on another fit than its
tables'. The label-overlap table is recorded too, from a folder whose label stages are the tables'.

Each comparison is read at one budget: the largest its methods were configured with, or for the
sweeps (threshold, fixed lengths) the smallest (the maze's sweeps run at 100k beside main
comparisons at 300k); a longer run is cut there (its rows up to it), a method run with a smaller
budget is read at its own (the table says so), and a run that has not reached its budget yet is
left out and counted. Cells are mean +- 95 % CI half-width over the seeds
(Student t). "mean choice" evaluates the policy's mean skill (or action), "sampled" draws it, as
training does; both on the same episodes (``eval_policy: both``).
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from ....config import from_dict, load_config, to_dict
from ....io import finite_or_none, write_json_atomic
from ....methods import METHODS
from ....runs import metric_float
from ...pipeline import PipelineConfig, label_suffix, skills_name
from ...report import ci_cell, fresh_evaluations, headline_metric, load_run, plot_curves


@dataclass
class Comparison:
    slug: str
    title: str
    methods: list[str]  # registry names; spirl-fixed-* entries are taken from the runs that exist
    # its budget: the largest its methods were configured with (a method with a smaller one is read at
    # its own), or with `sweep` the smallest (a sweep's methods run at a smaller budget than the main
    # comparisons on the maze, and the methods they share with those, NBDI and SPiRL, are cut to it)
    sweep: bool = False


COMPARISONS = [
    Comparison("flat", "Flat baselines (the paper's Figure 4)", ["sac", "sac-novelty", "bc-sac", "iql-sac", "spirl",
                                                                  "nbdi"]),
    Comparison("criteria", "Terminating criteria: which novelty (Figure 5a)", ["spirl", "nbdi-state", "nbdi-action",
                                                                               "nbdi"]),
    Comparison("variable", "Other variable-length methods (Figure 5b; LOVE not implemented)",
               ["spirl", "relative-novelty", "nbdi"]),
    Comparison("ablations", "No termination distribution, cumulative sum (Figures 9b, 9c)",
               ["spirl", "nbdi-notermdistr", "nbdi-cumsum", "nbdi"]),
    Comparison("threshold", "Threshold: the novelty percentile (Figure 9a)", ["spirl", "nbdi-p90", "nbdi-p95", "nbdi",
                                                                              "nbdi-p99"], sweep=True),
    Comparison("fixed", "SPiRL at fixed lengths, the avg-fixed length among them (Figure 11)",
               ["spirl", "spirl-fixed-*", "nbdi"], sweep=True),
]


def _cut(run: dict, steps: float) -> dict:
    return {**run, "rows": [r for r in run["rows"] if metric_float(r["env_steps"]) <= steps]}


def run_figures(run: dict, metric: str) -> dict[str, float]:
    rows = run["rows"]

    def col(key: str) -> np.ndarray:
        return np.array([metric_float(r.get(key)) for r in rows])

    steps = col("env_steps")
    horizon = steps[-1]
    late = fresh_evaluations(steps, run["cfg"]) & (steps > 0.5 * horizon)
    sampled = metric.replace("eval_", "eval_sample_")
    train = col(metric.replace("eval_", ""))
    tr = train[(steps > 0.9 * horizon) & np.isfinite(train)]
    choices = np.nan_to_num(col("choices"))
    skills = METHODS[run["cfg"]["method"]].uses_skills if run["cfg"]["method"] in METHODS else True

    def weighted(key: str) -> float:
        v = col(key)
        ok = np.isfinite(v) & (choices > 0)
        return float((v[ok] * choices[ok]).sum() / choices[ok].sum()) if skills and ok.any() else math.nan

    return {"mean choice, final": col(metric)[-1], "mean choice, 2nd half": np.nanmean(col(metric)[late]),
            "sampled, final": col(sampled)[-1] if sampled in rows[-1] else math.nan,
            "sampled, 2nd half": np.nanmean(col(sampled)[late]) if sampled in rows[-1] else math.nan,
            "training, last 10 %": float(tr.mean()) if len(tr) else math.nan,
            "mean skill length": weighted("skill_len_mean"), "skills < H": weighted("skill_frac_short")}


# what a record keeps of an rl run's metrics rows: the columns the tables and curves read
RECORD_COLUMNS = ("env_steps", "choices", "skill_len_mean", "skill_frac_short", "success", "score", "return")


# the figure that tells one fit of an upstream stage from another, per table of the record
FIT_FIELDS = {"labels": "threshold", "skills": "best_val_loss"}


def record_pipeline(pipeline: dict, where: str) -> PipelineConfig:
    """The pipeline config a record keeps. A record whose config has no ``seed_scope`` was made
    with one skill fit shared by every seed (``seed_scope: rl``)."""
    return from_dict(PipelineConfig, {"seed_scope": "rl", **pipeline}, where)


def run_stages(method: str, cfg: PipelineConfig, seed: Optional[int] = None) -> dict[str, list[str]]:
    """The label stages and skill model an rl run of ``method`` (and ``seed``, where the seed reaches
    the skill fit) uses, by their names in the record's tables (labels: the summaries' file names;
    skills: the stages' names)."""
    spec = METHODS.get(method)
    if spec is None:
        return {}
    labels = []
    if spec.uses_labels:
        suffix = label_suffix(spec, cfg)
        labels.append(f"labels_{suffix}.json" if suffix else "labels.json")
    if spec.uses_novelty_at_run_time:
        labels.append("labels.json")  # run-time novelty ends skills at NBDI's labels' threshold
    return {"labels": labels, "skills": [skills_name(spec, cfg, seed)] if spec.uses_skills else []}


def fit_figures(method: str, seed: Optional[int], cfg: PipelineConfig, tables: dict) -> dict:
    """The figures (FIT_FIELDS) of the upstream fits a run of ``method`` and ``seed`` is made on, read
    from ``tables`` (a record's or a run folder's labels and skills)."""
    out: dict[str, dict] = {}
    for key, names in run_stages(method, cfg, seed).items():
        for name in names:
            entry = tables.get(key, {}).get(name)
            if entry is not None:
                out.setdefault(key, {})[name] = entry.get(FIT_FIELDS[key])
    return out


def run_record(run: dict, upstream: Optional[dict] = None) -> dict:
    """An rl run as a record keeps it: its config's method, env, seed and budget, the rows'
    evaluation and training columns and the figures of the upstream fits it was made on."""
    keep = [k for k in run["rows"][-1] if k in RECORD_COLUMNS or k.startswith("eval_")]
    return {"cfg": {k: run["cfg"].get(k) for k in ("method", "env", "seed", "steps", "eval_interval")},
            "rows": [{k: finite_or_none(metric_float(r.get(k))) for k in keep} for r in run["rows"]],
            "upstream": upstream or {}}


def upstream_record(root: Path) -> dict:
    """The pipeline's config, the figures the labels table reads (label stages' summaries, skills
    stages' held-out figures) and the label-overlap table, from the run folder."""
    if not (root / "pipeline.yaml").exists():
        return {}
    labels = {p.name: json.loads(p.read_text()) for p in sorted((root / "novelty").glob("labels*.json"))}
    skills = {p.stem: json.loads(p.read_text())["summary"] for p in sorted((root / "stages").glob("skills_*.json"))}
    out = {"pipeline": to_dict(load_config(PipelineConfig, root / "pipeline.yaml")), "labels": labels,
           "skills": skills}
    overlap = label_overlap(root)
    if overlap is not None:
        out["label_overlap"] = overlap
    return out


def upstream_mismatches(record: dict, upstream: dict) -> list[str]:
    """The label stages and skill models that the record and the run folder both hold but with other
    figures (threshold, held-out loss): the folder's runs were made on another fit of the upstream
    stages than the recorded runs (another machine type, another config); the page lists which
    runs were made on which (``other_fits``)."""
    out = []
    for key, field in FIT_FIELDS.items():
        for name, new in upstream.get(key, {}).items():
            old = record.get(key, {}).get(name)
            if old is not None and old.get(field) != new.get(field):
                out.append(f"{name}: {field} {old.get(field)} recorded, {new.get(field)} in the run folder")
    return out


def _made_on(run: dict, key: str, name: str, entry: dict) -> bool:
    return name in run.get("upstream", {}).get(key, {}) and run["upstream"][key][name] == entry.get(FIT_FIELDS[key])


def merge_record(record: dict, runs: dict[str, dict], upstream: dict) -> dict:
    """``record`` updated with the run folders found: a folder replaces its recorded copy unless
    the copy reached more env steps (a rerun in progress does not shorten a finished run). A
    recorded fit of a label stage or skill model stays in the tables while a run made on it is
    recorded; the folder's other fit of it is then kept in its runs' figures alone."""
    merged = {}
    old_cfg = record_pipeline(record["pipeline"], "the record's pipeline") if record.get("pipeline") else None
    for name, rec in record.get("runs", {}).items():
        if "upstream" not in rec and old_cfg is not None:
            # recorded before runs kept their fits' figures: made on the record's tables
            rec = {**rec, "upstream": fit_figures(rec["cfg"]["method"], rec["cfg"].get("seed"), old_cfg, record)}
        merged[name] = rec
    new_cfg = record_pipeline(upstream["pipeline"], "the folder's pipeline") if upstream.get("pipeline") \
        else None
    for name, run in runs.items():
        old = merged.get(name)
        if old is None or metric_float(old["rows"][-1]["env_steps"]) <= metric_float(run["rows"][-1]["env_steps"]):
            fits = {} if new_cfg is None else fit_figures(run["cfg"]["method"], run["cfg"].get("seed"), new_cfg,
                                                          upstream)
            merged[name] = run_record(run, fits)
    out = {**record, "runs": dict(sorted(merged.items()))}
    if upstream.get("pipeline"):
        out["pipeline"] = upstream["pipeline"]
    for key in FIT_FIELDS:
        table = dict(record.get(key, {}))
        for name, entry in upstream.get(key, {}).items():
            old = table.get(name)
            if old is None or not any(_made_on(r, key, name, old) for r in merged.values()):
                table[name] = entry
        if table:
            out[key] = table
    overlap = upstream.get("label_overlap")
    if overlap is not None and all(out.get("labels", {}).get(name, {}).get("threshold") == threshold
                                   for name, threshold in overlap["thresholds"].items()):
        out["label_overlap"] = overlap
    return out


def other_fits(record: dict) -> list[str]:
    """One line per upstream fit that recorded runs were made on but the record's tables do not
    hold: the stage, its figure and the table's, and the runs."""
    groups: dict[tuple, list[dict]] = {}
    for rec in record.get("runs", {}).values():
        for key, fits in rec.get("upstream", {}).items():
            for name, value in fits.items():
                entry = record.get(key, {}).get(name)
                if entry is not None and entry.get(FIT_FIELDS[key]) != value:
                    groups.setdefault((key, name, value, entry.get(FIT_FIELDS[key])), []).append(rec)
    lines = []
    for (key, name, value, table), recs in sorted(groups.items(), key=lambda kv: kv[0][:2]):
        by_method: dict[str, list[str]] = {}
        for rec in recs:
            by_method.setdefault(rec["cfg"]["method"], []).append(str(rec["cfg"]["seed"]))
        who = "; ".join(f"{METHODS[m].label if m in METHODS else m} seed{'s' if len(s) > 1 else ''} "
                        f"{', '.join(sorted(s))}" for m, s in sorted(by_method.items()))
        what = "threshold" if key == "labels" else "held-out loss"
        lines.append(f"`{name}` at {what} {value:.4g} (the tables' {table:.4g}): {who}")
    return lines


def labels_and_skills(record: dict, notes: bool = True) -> None:
    """Per method with a variable-length skill model: its labels (the pipeline's label stage) and
    the skill model's held-out termination figures (its skills stage)."""
    cfg = record_pipeline(record["pipeline"], "the record's pipeline")
    print("## Labels and skill models\n")
    print("| method | threshold | decision points | mean skill length | skills ending at a decision point "
          "| held-out termination precision / recall / F1 | held-out action MSE |")
    print("|---|---|---|---|---|---|---|")
    shown = set()  # skill models in the table: nbdi-fixed runs nbdi's, nbdi-pP at the pipeline's percentile is nbdi
    for spec in METHODS.values():  # every method whose labels this pipeline made
        suffix = label_suffix(spec, cfg)
        lab = record["labels"].get(f"labels_{suffix}.json" if suffix else "labels.json")
        # one fit per seed (seed_scope: skills): the first seed's stands for them
        name = skills_name(spec, cfg, cfg.seeds[0])
        if not spec.uses_labels or lab is None or name in shown:
            continue
        shown.add(name)
        model = record["skills"].get(name)
        dps = f"{100 * lab['decision_point_fraction']:.1f} %" if lab and spec.segmentation == "threshold" else "-"
        cells = ["-"] * 4 if lab is None else [
            f"{lab['threshold']:.3g}", dps, f"{lab['mean_skill_length']:.1f}",
            f"{100 * lab['skills_ended_at_decision_point']:.0f} %"]
        if model is None:
            cells += ["not fit yet", ""]
        else:
            cells += [" / ".join(f"{model[f'val_termination_{k}']:.2f}" for k in ("precision", "recall", "f1")),
                      f"{model['val_action_mse']:.3f}"]
        print(f"| {spec.label} | " + " | ".join(cells) + " |")
    if not notes:
        print()
        return
    print("\nNBDI-NoTermDistr has no labels of its own: its skills are SPiRL's at H = 30 (learnt without "
          "termination), ended at run time by the novelty module at NBDI's labels' threshold. The cumulative-sum "
          "threshold is the sum at which that rule makes as many skills as NBDI's labels.\n")


def _near(x: np.ndarray, y: np.ndarray, window: int) -> float:
    """The share of ``x``'s True steps with a True step of ``y`` at most ``window`` steps away."""
    xi, yi = np.flatnonzero(x), np.flatnonzero(y)
    if not len(xi) or not len(yi):
        return math.nan
    j = np.clip(np.searchsorted(yi, xi), 1, len(yi) - 1) if len(yi) > 1 else np.zeros(len(xi), int)
    gap = np.minimum(np.abs(yi[j] - xi), np.abs(yi[np.maximum(j - 1, 0)] - xi))
    return float((gap <= window).mean())


def label_overlap(root: Path, window: int = 2) -> Optional[dict]:
    """How far the variants' termination labels (beta = 1 steps of the demonstrations) agree: per
    pair, the share of the row's labels with one of the column's within ``window`` steps (``near``)
    and at the same step (``exact``); with the thresholds of the label stages compared. None with
    fewer than two variants' labels in the folder."""
    import h5py

    cfg = load_config(PipelineConfig, root / "pipeline.yaml")
    files: dict[str, Path] = {}
    for spec in METHODS.values():
        if spec.uses_labels and spec.percentile in (None, cfg.label_percentile):
            suffix = label_suffix(spec, cfg)
            path = root / "novelty" / (f"labels_{suffix}.h5" if suffix else "labels.h5")
            if path.exists() and path not in files.values():
                files[spec.label] = path
    if len(files) < 2:  # one variant's labels: nothing to compare
        return None
    beta, thresholds = {}, {}
    for label, path in files.items():
        with h5py.File(path, "r") as f:
            beta[label] = f["steps/termination"][()].astype(bool)
        summary = path.with_suffix(".json")
        if summary.exists():
            thresholds[summary.name] = json.loads(summary.read_text()).get("threshold")
    return {"window": window, "thresholds": thresholds, "rows": [
        {"labels_of": a, "count": int(x.sum()), "near": [_near(x, y, window) for y in beta.values()],
         "exact": [float((x & y).sum() / max(1, x.sum())) for y in beta.values()]} for a, x in beta.items()]}


def print_label_overlap(overlap: dict) -> None:
    rows = overlap["rows"]
    print("### Where the variants' labels end skills: shared termination labels "
          f"(within {overlap['window']} steps; exact)\n")
    print("| labels of | " + " | ".join(r["labels_of"] for r in rows) + " |")
    print("|---|" + "---|" * len(rows))
    for r in rows:
        print(f"| {r['labels_of']} ({r['count']} labels) | " + " | ".join(
            f"{near:.2f} ({exact:.2f})" for near, exact in zip(r["near"], r["exact"])) + " |")
    print()


def main(root: Path, slug: str, only: Optional[list[str]] = None, record_path: Optional[Path] = None,
         pictures: Path = Path("docs/results"), command: str = "") -> None:
    """Print the page (markdown) of the comparisons ``only`` (default all) over the rl runs of
    ``root`` (and ``record_path``'s, which it updates); its curves go to ``pictures``, named by
    ``slug``; ``command`` is the one the page names as its maker."""
    unknown = sorted(set(only or []) - {c.slug for c in COMPARISONS})
    if unknown:
        raise ValueError(f"unknown comparison(s) {', '.join(unknown)}; known: {', '.join(c.slug for c in COMPARISONS)}")
    comparisons = COMPARISONS if only is None else [c for c in COMPARISONS if c.slug in only]
    found = {}
    for p in sorted((root / "rl").glob("*/metrics.csv")):
        try:
            found[p.parent.name] = load_run(p.parent)
        except ValueError:  # started, nothing logged yet
            continue
    upstream = upstream_record(root)
    record = upstream
    if record_path is not None:
        old = json.loads(record_path.read_text()) if record_path.exists() else {}
        for line in upstream_mismatches(old, upstream):
            print(f"warning: {record_path} and {root} differ upstream: {line}", file=sys.stderr)
        record = merge_record(old, found, upstream)
        write_json_atomic(record_path, record)
        found = {name: {"path": None, **rec} for name, rec in record["runs"].items()}
    runs = list(found.values())
    by_method: dict[str, list[dict]] = {}
    for r in runs:
        by_method.setdefault(r["cfg"]["method"], []).append(r)
    env = runs[0]["cfg"]["env"] if runs else "?"
    what = "the tables" if only is None else "; ".join(c.title for c in comparisons)
    print(f"# Baselines and ablations on {env}: {what}\n")
    source = f"the rl runs of `{root}`" + ("" if record_path is None else f" and those recorded in `{record_path}`")
    print(f"Generated by `{command or 'nbdi study baselines'}` from {source}; the "
          "reading is in docs/results/baselines/baselines.md. Cells: mean +- 95 % CI over the seeds that reached the "
          "comparison's budget (Student t).\n")
    if record.get("pipeline"):
        labels_and_skills(record, notes=any(c.slug == "ablations" for c in comparisons))
    others = other_fits(record)
    if others:
        print("Runs made on another fit of an upstream stage than these tables' (a rerun of the stage "
              "on another machine type: docs/results/baselines/baselines.md):\n")
        print("\n".join(f"- {line}" for line in others) + "\n")
    if record.get("label_overlap"):
        print_label_overlap(record["label_overlap"])
    for comp in comparisons:
        names = []
        for m in comp.methods:
            fixed = sorted((k for k in by_method if k.startswith("spirl-fixed-")),
                           key=lambda k: int(k.rsplit("-", 1)[1]))
            names += fixed if m == "spirl-fixed-*" else [m]
        budgets = [by_method[m][0]["cfg"]["steps"] for m in names if m in by_method]
        steps = (min(budgets) if comp.sweep else max(budgets)) if budgets else 0
        print(f"## {comp.title}, {steps / 1000:.0f}k env steps\n")
        metric = headline_metric(runs) if runs else "eval_success"
        groups, rows = {}, []
        for m in names:
            label = METHODS[m].label if m in METHODS else m
            have = by_method.get(m, [])
            own = min(steps, have[0]["cfg"]["steps"]) if have else steps  # a method with a smaller budget: its own
            done = [_cut(r, own) for r in have if metric_float(r["rows"][-1]["env_steps"]) >= own]
            if done:
                groups[(env, m)] = done
            figs = [run_figures(r, metric) for r in done]
            note = f"{len(done)}" + (f" (+{len(have) - len(done)} unfinished)" if len(have) > len(done) else "")
            rows.append((label, note + ("" if own == steps else f", {own / 1000:.0f}k steps"), figs))
        keys = list(run_figures(next(iter(groups.values()))[0], metric)) if groups else []
        print("| method | seeds | " + " | ".join(keys) + " |")
        print("|---|---|" + "---|" * len(keys))
        for label, note, figs in rows:
            cells = [ci_cell([f[k] for f in figs], ".1f" if k == "mean skill length" else ".2f") for k in keys]
            print(f"| {label} | {note} | " + " | ".join(cells if figs else ["not run yet"] + [""] * (len(keys) - 1))
                  + " |")
        print()
        if groups:
            what = metric.replace("eval_", "")
            for key, ylabel in ((metric, f"evaluation {what} (mean choice)"),
                                (metric.replace("eval_", "eval_sample_"), f"evaluation {what} (sampled)")):
                png = Path(pictures) / f"baselines_{slug}_{comp.slug}_{key}.png"
                plot_curves(groups, env, key, png, ylabel, bounds=(0.0, 1.0) if key.endswith("success") else
                            (-np.inf, np.inf))
                print(f"![{comp.slug}, {ylabel}]({png.name})")
            print()

