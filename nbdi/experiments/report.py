"""``nbdi report RUNS... --out DIR``: learning curves (mean and 95 % CI over seeds), the results
table in the paper's form (environment x method) and the skill-length table, from rl run folders.

Runs are grouped by ``(env, method)`` from their ``config.yaml``; seeds are the runs of a group.
"Final" is the evaluation success (or return, for tasks without success) at the last logged row,
mean +- standard deviation over seeds; "train" is the training episodes' success over the last
10 % of env steps (or the last episodes before, when none ended there); "2nd-half evals" is the
mean of every evaluation after half the env steps (per seed, then mean +- std over seeds), a
steadier figure than the final evaluation's few episodes. The CI is
``mean +- t_{0.975, n-1} s / sqrt(n)``.

``paired.md`` (and ``paired.json``) set NBDI against every other method of an env run by run,
paired by seed: the per-seed differences of the headline (the sampled policy's evaluations over
the second half), of the sampled final evaluation and of the mean choice's second half, with the
95 % paired bootstrap interval of their mean. With ``seed_scope: skills`` a seed is one skill fit
and one agent on the same data, so the pairs differ only by the method.
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from pathlib import Path
from typing import Optional

import numpy as np
import yaml

from ..defaults import SKILL_LENGTH_TABLE
from ..io import write_json_atomic, write_text_atomic
from ..methods import METHODS
from ..plots import save_figure
from ..runs import metric_float, read_metrics

METHOD_ORDER = list(METHODS)  # the registry's order (nbdi.methods): sac, ..., spirl, nbdi, its variants
METHOD_NAMES = {name: m.label for name, m in METHODS.items()}
def t975(dof: int) -> float:
    """The two-sided 95 % Student t quantile at ``dof`` degrees of freedom (NaN below 1)."""
    # here, not at the top: scipy.special takes ~0.7 s to import, and every `nbdi` command imports
    # this module to build its parser
    from scipy.special import stdtrit

    return float(stdtrit(dof, 0.975)) if dof >= 1 else math.nan


def ci_cell(values: list[float], fmt: str = ".2f") -> str:
    """``mean +- half-width`` of the 95 % Student t interval over the finite values (one value: itself;
    none: ``-``), as the results tables write a cell."""
    a = np.array([v for v in values if np.isfinite(v)], float)
    if not len(a):
        return "-"
    if len(a) == 1:
        return f"{a[0]:{fmt}}"
    half = t975(len(a) - 1) * a.std(ddof=1) / math.sqrt(len(a))
    return f"{a.mean():{fmt}} +- {half:{fmt}}"


def bootstrap_interval(x: np.ndarray, n: int = 10_000, seed: int = 0) -> tuple[float, float]:
    """The 95 % percentile-bootstrap interval of the mean of ``x`` (``n`` resamples, a fixed draw)."""
    means = np.random.default_rng(seed).choice(np.asarray(x, float), (n, len(x))).mean(1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def load_run(path: Path) -> dict:
    cfg_path = path / "config.yaml"
    if not cfg_path.exists() or not (path / "metrics.csv").exists():
        raise ValueError(f"{path}: not an rl run folder (expected config.yaml and metrics.csv from `nbdi rl`)")
    cfg = yaml.safe_load(cfg_path.read_text())
    if "method" not in cfg or "env" not in cfg:
        raise ValueError(f"{path}/config.yaml: no 'method' / 'env': not a `nbdi rl` run")
    rows = read_metrics(path)
    if not rows:
        raise ValueError(f"{path}/metrics.csv: no rows yet")
    return {"path": path, "cfg": cfg, "rows": rows}


def _series(rows, key):
    return np.array([metric_float(r.get(key)) for r in rows])


def fresh_evaluations(steps: np.ndarray, cfg: dict) -> np.ndarray:
    """Rows that hold a new evaluation: metrics rows repeat the last one until the next. `nbdi rl`
    evaluates when the env steps cross a multiple of ``eval_interval``, and at the end."""
    interval = cfg.get("eval_interval")
    if not interval:
        return np.ones(len(steps), bool)
    block = steps // interval
    fresh = np.diff(np.r_[0, block]) > 0
    if "steps" in cfg and len(steps) and steps[-1] >= cfg["steps"]:
        fresh[-1] = True
    return fresh


# what the table and the curves report, the first the runs have: the environment's episode score
# (info["score"], e.g. blocks stacked), else the success rate, else the return
METRICS = {"eval_score": ("evaluation score", "training score"),
           "eval_success": ("evaluation success rate", "training success rate"),
           "eval_return": ("evaluation return", "training return")}


def headline_metric(runs: list[dict]) -> str:
    for metric in ("eval_score", "eval_success"):
        if any(np.isfinite(_series(r["rows"], metric)).any() for r in runs):
            return metric
    return "eval_return"


def summarise_group(runs: list[dict]) -> dict:
    horizon_steps = min(metric_float(r["rows"][-1]["env_steps"]) for r in runs)
    metric = headline_metric(runs)
    sampled_metric = metric.replace("eval_", "eval_sample_")  # eval_policy both
    finals, trains, late_evals, sampled_finals, sampled_late = [], [], [], [], []
    bins_total: dict[str, float] = {}
    n_choices = 0.0
    for r in runs:
        rows = [row for row in r["rows"] if metric_float(row["env_steps"]) <= horizon_steps]
        finals.append(metric_float(rows[-1][metric]))
        steps = _series(rows, "env_steps")
        # every evaluation of the second half: less noisy than the final one alone (8 episodes)
        ev = _series(rows, metric)[fresh_evaluations(steps, r["cfg"]) & (steps > 0.5 * horizon_steps)]
        late_evals.append(float(np.nanmean(ev)) if np.isfinite(ev).any() else math.nan)
        if sampled_metric in rows[-1]:
            sampled_finals.append(metric_float(rows[-1][sampled_metric]))
            sev = _series(rows, sampled_metric)[fresh_evaluations(steps, r["cfg"]) & (steps > 0.5 * horizon_steps)]
            sampled_late.append(float(np.nanmean(sev)) if np.isfinite(sev).any() else math.nan)
        late = steps > 0.9 * horizon_steps
        series = _series(rows, metric.replace("eval_", ""))
        tr = series[late]
        if not np.isfinite(tr).any():  # no episode ended in the last 10 %: the last one that did
            tr = series[np.isfinite(series)][-1:]
        trains.append(float(np.nanmean(tr)) if len(tr) else math.nan)
        for row in rows:
            c = metric_float(row.get("choices"))
            if not np.isfinite(c) or c == 0:
                continue
            n_choices += c
            for k, v in row.items():
                if k.startswith("skill_len_") and k != "skill_len_mean" and np.isfinite(metric_float(v)):
                    bins_total[k] = bins_total.get(k, 0.0) + c * metric_float(v)
            if np.isfinite(metric_float(row.get("skill_frac_short"))):
                bins_total["short"] = bins_total.get("short", 0.0) + c * metric_float(row["skill_frac_short"])
    f = np.array(finals)
    return {"metric": metric, "seeds": len(runs), "env_steps": horizon_steps,
            "final_mean": float(np.nanmean(f)), "final_std": float(np.nanstd(f)),
            "finals": [float(x) for x in f], "train_late_mean": float(np.nanmean(trains)),
            "late_eval_mean": float(np.nanmean(late_evals)), "late_eval_std": float(np.nanstd(late_evals)),
            "late_evals": [float(x) for x in late_evals], "run_seeds": [r["cfg"].get("seed") for r in runs],
            "skill_lengths": {k: v / n_choices for k, v in bins_total.items()} if n_choices else {},
            "runs": [str(r["path"]) for r in runs], **_sampled_summary(sampled_finals, sampled_late, len(runs))}


def _sampled_summary(finals: list[float], late: list[float], n_runs: int) -> dict:
    """The sampled policy's evaluation (``eval_policy: both``), when every run has it."""
    if len(finals) != n_runs or not n_runs:
        return {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return {"sampled_final_mean": float(np.nanmean(finals)), "sampled_final_std": float(np.nanstd(finals)),
                "sampled_late_eval_mean": float(np.nanmean(late)), "sampled_finals": [float(x) for x in finals],
                "sampled_late_evals": [float(x) for x in late]}


def curves(runs: list[dict], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and 95 % CI half-width of ``key`` over seeds, at every env step a run logged between the
    latest first row and the earliest last row; each run contributes its last row at or before that
    step. Runs that log on one grid are compared row by row; a run whose rows sit elsewhere (another
    ``log_interval``, or rows shifted by a resume) still counts at every step, with the value it held
    there, where an intersection of the grids would leave the curve a few far-apart points."""
    grids = [_series(r["rows"], "env_steps") for r in runs]
    lo, hi = max(g[0] for g in grids), min(g[-1] for g in grids)
    x = np.unique(np.concatenate([g[(g >= lo) & (g <= hi)] for g in grids]))
    ys = []
    for r, g in zip(runs, grids):
        y = _series(r["rows"], key)
        ys.append(y[np.searchsorted(g, x, side="right") - 1])  # rows are in env-step order
    y = np.array(ys, dtype=float).reshape(len(runs), len(x))
    n = np.isfinite(y).sum(0)
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns (e.g. before the first eval)
        mean = np.nanmean(y, 0) if len(y) else np.zeros(0)
        sd = np.nanstd(y, 0, ddof=1) if len(y) > 1 else np.zeros_like(mean)
        half = np.array([t975(int(k) - 1) for k in n]) * sd / np.sqrt(np.maximum(n, 1))
    return x, mean, np.nan_to_num(half)


# the figures a paired comparison sets side by side, per run: the headline first (fixed before the
# runs: the sampled policy's evaluations over the second half), then the final evaluation and the
# mean choice's second half
PAIRED_FIGURES = (("sampled, 2nd half", "sampled_late_evals"), ("sampled, final", "sampled_finals"),
                  ("mean choice, 2nd half", "late_evals"))


def paired_differences(reference: dict, control: dict) -> dict:
    """``reference`` minus ``control`` (two :func:`summarise_group` summaries of one env), run by run
    over the seeds both have (same seed: same data, and where the seed scope says so the same
    upstream fits' seed): per figure of PAIRED_FIGURES the per-seed differences, their mean and the
    95 % paired bootstrap interval of the mean. Figures a group lacks (no sampled evaluations) are
    left out."""
    ref = dict(zip(reference["run_seeds"], range(len(reference["run_seeds"]))))
    ctl = dict(zip(control["run_seeds"], range(len(control["run_seeds"]))))
    seeds = sorted(set(ref) & set(ctl), key=str)
    out: dict = {"seeds": seeds, "figures": {}}
    for name, key in PAIRED_FIGURES:
        if key not in reference or key not in control:
            continue
        d = np.array([reference[key][ref[s]] - control[key][ctl[s]] for s in seeds], float)
        d = d[np.isfinite(d)]
        if not len(d):
            continue
        lo, hi = bootstrap_interval(d) if len(d) > 1 else (None, None)  # one seed: no interval
        out["figures"][name] = {"differences": d.tolist(), "mean": float(d.mean()), "low": lo, "high": hi}
    return out


def paired_table(table: dict, reference: str = "nbdi") -> tuple[str, dict]:
    """Per env, ``reference`` against every other group of the report, paired by seed: the markdown
    table (empty where no env has the reference and another group) and the figures."""
    pairs: dict[str, dict] = {}
    for key, s in table.items():
        env, method = key.split("|", 1)
        ref = table.get(f"{env}|{reference}")
        if method != reference and ref is not None:
            pairs[key] = paired_differences(ref, s)
    names = [n for n, _ in PAIRED_FIGURES]
    lines = [f"| task | {display_name(reference)} minus | seeds | " + " | ".join(names) + " |",
             "|---|---|---|" + "---|" * len(names)]
    order = {m: i for i, m in enumerate(METHOD_ORDER)}
    for key in sorted(pairs, key=lambda k: (k.split("|")[0], order.get(k.split("|", 1)[1], len(order)), k)):
        env, method = key.split("|", 1)
        p = pairs[key]
        cells = []
        for n in names:
            f = p["figures"].get(n)
            cells.append("-" if f is None else f"{f['mean']:+.2f}" + (
                f" [{f['low']:+.2f}, {f['high']:+.2f}]" if f["low"] is not None else ""))
        lines.append(f"| {env} | {display_name(method)} | {len(p['seeds'])} | " + " | ".join(cells) + " |")
    return ("\n".join(lines) + "\n" if pairs else ""), pairs


def group_order(groups: dict) -> list[str]:
    """The table's columns: the methods in the paper's order, then other groups (a sweep's
    members) in the order they came."""
    names = list(dict.fromkeys(g for _, g in groups))
    return [m for m in METHOD_ORDER if m in names] + [g for g in names if g not in METHOD_ORDER]


def display_name(group: str) -> str:
    return METHOD_NAMES.get(group, group)


def plot_curves(groups: dict, env: str, key: str, path: Path, ylabel: str,
                bounds: tuple[float, float] = (-np.inf, np.inf)) -> None:
    """Mean and 95 % CI over seeds; the band is clipped to ``bounds`` (a success rate's t
    interval over 3 seeds can reach far outside [0, 1]), and at 0 below when no run has a
    negative value of ``key`` (subtasks done, blocks stacked)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = np.concatenate([_series(r["rows"], key) for (e, _), rs in groups.items() if e == env for r in rs] or
                            [np.zeros(0)])
    if np.isfinite(values).any() and np.nanmin(values) >= 0:
        bounds = (max(bounds[0], 0.0), bounds[1])
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for method in group_order(groups):
        runs = groups.get((env, method))
        if not runs:
            continue
        x, m, h = curves(runs, key)
        ok = np.isfinite(m)
        if not ok.any():
            continue
        # markers where the points are few (a one-point curve is otherwise invisible)
        line, = ax.plot(x[ok], m[ok], marker="o" if ok.sum() <= 20 else None, markersize=3,
                        label=f"{display_name(method)} ({len(runs)} seed{'s' if len(runs) != 1 else ''})")
        lo, hi = np.clip(m - h, *bounds), np.clip(m + h, *bounds)
        ax.fill_between(x[ok], lo[ok], hi[ok], alpha=0.2, color=line.get_color())
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    ax.set_title(env)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    else:  # no method has a finite point (e.g. no training episode finished within the budget)
        ax.text(0.5, 0.5, "no data in these runs", ha="center", va="center", transform=ax.transAxes)
    save_figure(fig, path, dpi=110)


def write_report(run_paths: list[Path | str], out: Path | str, group_of: Optional[dict[str, str]] = None) -> dict:
    """The report over ``run_paths``, grouped by (env, method), or by (env, ``group_of[str(path)]``)
    where given (a sweep groups its runs by their swept values)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs = [load_run(Path(p)) for p in run_paths]
    groups: dict[tuple[str, str], list[dict]] = {}
    for p, r in zip(run_paths, runs):
        group = (group_of or {}).get(str(p), r["cfg"]["method"])
        groups.setdefault((r["cfg"]["env"], group), []).append(r)
    envs = sorted({e for e, _ in groups})
    table = {f"{e}|{m}": summarise_group(rs) for (e, m), rs in groups.items()}
    methods = group_order(groups)
    lines = ["| task | " + " | ".join(display_name(m) for m in methods) + " |",
             "|---|" + "---|" * len(methods)]
    for e in envs:
        cells = []
        for m in methods:
            s = table.get(f"{e}|{m}")
            cells.append("" if s is None else f"{s['final_mean']:.2f} +- {s['final_std']:.2f} "
                         f"(2nd-half evals {s['late_eval_mean']:.2f} +- {s['late_eval_std']:.2f}; "
                         f"train {s['train_late_mean']:.2f}; "
                         + (f"sampled policy {s['sampled_final_mean']:.2f} +- {s['sampled_final_std']:.2f}, "
                            f"2nd half {s['sampled_late_eval_mean']:.2f}; " if "sampled_final_mean" in s else "")
                         + f"n={s['seeds']}, {s['env_steps']:.0f} steps)")
        metric = next((table[f"{e}|{m}"]["metric"] for m in methods if f"{e}|{m}" in table), "")
        lines.append(f"| {e}, {metric.replace('eval_', '')} | " + " | ".join(cells) + " |")
    bins = [f"skill_len_{a}_{b}" for a, b in SKILL_LENGTH_TABLE] + ["short"]
    names = [f"{a}-{b}" if a != b else f"{a}" for a, b in SKILL_LENGTH_TABLE] + ["< H"]
    sl = ["| task | method | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    for e in envs:
        for m in methods:
            s = table.get(f"{e}|{m}")
            flat = all(r["cfg"]["method"] in METHODS and not METHODS[r["cfg"]["method"]].uses_skills
                       for r in groups.get((e, m), []))
            if s is None or flat or not s["skill_lengths"]:
                continue
            sl.append(f"| {e} | {display_name(m)} | " + " | ".join(
                f"{100 * s['skill_lengths'].get(b, 0.0):.1f} %" for b in bins) + " |")
    results_md = "\n".join(lines) + "\n"
    # no skill agents (flat SAC only): no skill-length table, rather than a header over nothing
    skills_md = "\n".join(sl) + "\n" if len(sl) > 2 else ""
    write_text_atomic(out / "results.md", results_md)
    if skills_md:
        write_text_atomic(out / "skill_lengths.md", skills_md)
    else:
        (out / "skill_lengths.md").unlink(missing_ok=True)
    paired_md, pairs = paired_table(table)
    if paired_md:
        write_text_atomic(out / "paired.md", paired_md)
    else:
        (out / "paired.md").unlink(missing_ok=True)
    write_json_atomic(out / "results.json", table)
    if pairs:
        write_json_atomic(out / "paired.json", pairs)
    plots = []
    for e in envs:
        slug = e.split("/")[-1].lower()
        metric = headline_metric([r for (env, _), rs in groups.items() if env == e for r in rs])
        kinds = ((metric, METRICS[metric][0]), (metric.replace("eval_", ""), METRICS[metric][1]))
        sampled = kinds[0][0].replace("eval_", "eval_sample_")
        if any(np.isfinite(_series(r["rows"], sampled)).any() for (env, _), rs in groups.items() if env == e
               for r in rs):  # eval_policy both: the sampled policy's curve too
            kinds = (*kinds, (sampled, kinds[0][1].replace("evaluation", "evaluation (sampled policy)")))
        for key, ylabel in kinds:
            p = out / f"curves_{slug}_{key}.png"
            plot_curves(groups, e, key, p, ylabel, bounds=(0.0, 1.0) if key.endswith("success") else (-np.inf, np.inf))
            plots.append(str(p))
    return {"out": str(out), "results": results_md, "skill_lengths": skills_md, "paired": paired_md, "plots": plots}


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="learning curves, results table and skill-length table from rl runs",
                       description="Summarise `nbdi rl` run folders: learning curves per environment (mean "
                                   "and 95%% CI over seeds), the results table in the paper's form "
                                   "(results.md, results.json) and the skill-length table (skill_lengths.md).")
    p.add_argument("runs", nargs="+", metavar="RUN", help="rl run folders (or folders holding them)")
    p.add_argument("--out", required=True, metavar="DIR")
    p.set_defaults(func=cmd_report)


def cmd_report(args: argparse.Namespace) -> int:
    paths = []
    for r in args.runs:
        p = Path(r)
        if (p / "config.yaml").exists():
            paths.append(p)
        elif p.is_dir():
            paths += sorted(c.parent for c in p.glob("*/config.yaml"))
        else:
            raise ValueError(f"{p}: not found")
    if not paths:
        raise ValueError("report: no rl run folders found in " + ", ".join(args.runs))
    rep = write_report(paths, args.out)
    print(rep["results"])
    for part in ("skill_lengths", "paired"):
        if rep[part]:
            print(rep[part])
    files = ", ".join(["results.md"] + [f"{part}.md" for part in ("skill_lengths", "paired") if rep[part]])
    print(f"wrote {rep['out']}/ ({files}, results.json, curves_*.png)", file=sys.stderr)
    return 0



