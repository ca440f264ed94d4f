"""The discrete grid-maze study (paper section 4.2 / Figure 3, and the appendix comparison of
discrete baselines): where does termination improvement happen, and which task-agnostic
measure finds it?

From goal-reaching demonstrations in a grid maze it computes, per cell:

- ``state_novelty``               chi(s) = 1/N(s)
- ``conditional_action_novelty``  mean over the cell's transitions of N(s)/N(s,a)
                                  (= the number of distinct moves taken there)
- ``state_action_novelty``        mean over the cell's transitions of 1/N(s,a)
- ``termination_improvement``     fraction of (goal, option) pairs with V(s) > Q(s,o), exactly
- ``relative_novelty``            mean relative-novelty score (Simsek & Barto 2004)
- ``bpe_terminations``            how often a BPE skill ends in the cell when 100 fresh
                                  goal-reaching trajectories are segmented
- ``nbdi_terminations``           fraction of the cell's transitions whose chi(s,a) is at or
                                  above the ``percentile``-th percentile (NBDI's decision points)

and writes ``maps.json``, heatmaps in the paper's style, a text summary and a metrics CSV.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import numpy as np

from ..io import json_line

if TYPE_CHECKING:
    from ..envs.grid_maze import Layout

MAP_NAMES = ("state_novelty", "conditional_action_novelty", "state_action_novelty",
             "termination_improvement", "relative_novelty", "bpe_terminations", "nbdi_terminations")
TITLES = {
    "state_novelty": "state novelty 1/N(s)",
    "conditional_action_novelty": "cond. action novelty N(s)/N(s,a)",
    "state_action_novelty": "state-action novelty 1/N(s,a)",
    "termination_improvement": "termination improvement",
    "relative_novelty": "relative novelty",
    "bpe_terminations": "BPE (MDL) terminations",
    "nbdi_terminations": "NBDI terminations",
}


@dataclass
class GridStudyConfig:
    layout: Optional[str] = None  # built-in name (grid8, grid21) or a text file; default grid8
    size: Optional[int] = None  # instead of a layout: a random maze of this size, from --seed
    seed: int = 0
    regime: Optional[str] = None  # fixed (S to each G) | random (random start and goal); auto
    trajectories: int = 100  # random regime: number of demonstrations
    trajectories_per_goal: int = 3  # fixed regime (paper: 3 per goal, 3 goals)
    option_length: int = 3  # paper appendix: every option has length 3
    gamma: float = 0.95  # discount of the SMDP on which options are evaluated
    ti_max_goals: Optional[int] = 50  # random regime: goals evaluated (a random subset if more)
    n_lag: int = 3  # relative novelty window
    relative_novelty_exponent: float = -0.5  # novelty = N(s)^exponent (Simsek & Barto)
    bpe_vocab_size: int = 20  # 4 moves + 16 merged skills
    eval_trajectories: int = 100  # goal-reaching trajectories segmented by BPE
    percentile: float = 90.0  # NBDI decision points: chi(s,a) at or above this percentile
    top_k: int = 5  # cells listed per map in the summary


@dataclass
class Demonstrations:
    cells: list[np.ndarray]  # (T+1,) each
    actions: list[np.ndarray]  # (T,) each
    starts: list[int]
    goals: list[int]


def resolve_layout(cfg: GridStudyConfig) -> tuple[Layout, str]:
    from ..envs.grid_maze import GRID8, Layout, generate_layout

    if cfg.layout is not None and cfg.size is not None:
        raise ValueError("give either --layout or --size, not both")
    if cfg.size is not None:
        return generate_layout(cfg.size, cfg.seed), f"random maze {cfg.size}x{cfg.size} (seed {cfg.seed})"
    if cfg.layout is None:
        return Layout(GRID8), "grid8"
    return Layout.named(cfg.layout), str(cfg.layout)


def resolve_regime(cfg: GridStudyConfig, layout: Layout) -> str:
    has_sg = bool(layout.starts) and bool(layout.goals)
    regime = cfg.regime or ("fixed" if has_sg else "random")
    if regime not in ("fixed", "random"):
        raise ValueError(f"regime must be 'fixed' or 'random', got '{regime}'")
    if regime == "fixed" and not has_sg:
        raise ValueError("the fixed regime needs a layout with an S and at least one G")
    return regime


def collect(layout: Layout, regime: str, n: int, per_goal: int, rng: np.random.Generator) -> Demonstrations:
    """Expert demonstrations: ``fixed`` = ``per_goal`` from S to every G; ``random`` = ``n`` with
    a random start and a different random goal each (reachable)."""
    from ..envs.grid_maze import ShortestPathExpert

    expert = ShortestPathExpert(layout)
    pairs: list[tuple[int, int]] = []
    if regime == "fixed":
        s = layout.starts[0]
        pairs = [(s, g) for g in layout.goals for _ in range(per_goal)]
    else:
        free = layout.free_cells
        if len(free) < 2:
            raise ValueError("the random regime needs at least two free cells")
        for _ in range(n):
            s, g = rng.choice(free, size=2, replace=False)
            pairs.append((int(s), int(g)))
    cells, actions = [], []
    for s, g in pairs:
        c, a = expert.trajectory(s, g, rng)
        cells.append(c)
        actions.append(a)
    return Demonstrations(cells, actions, [p[0] for p in pairs], [p[1] for p in pairs])


def cell_degrees(layout: Layout) -> np.ndarray:
    """Number of free 4-neighbours of each cell (1 dead end, 2 corridor, 3+ junction)."""
    nxt = layout.next_cells()
    return (nxt != np.arange(len(nxt))[:, None]).sum(axis=1)


def compute_maps(layout: Layout, demos: Demonstrations, eval_demos: Demonstrations, cfg: GridStudyConfig,
                 rng: np.random.Generator) -> tuple[dict[str, np.ndarray], dict]:
    from ..analysis.termination_improvement import OptionTable, termination_improvement_map
    from ..baselines.bpe import learn_bpe
    from ..baselines.relative_novelty import relative_novelty_scores, state_novelty, visit_counts
    from ..novelty.counts import CountNovelty

    n = layout.shape[0] * layout.shape[1]
    counts = CountNovelty.fit(zip(demos.cells, demos.actions), n, 4)
    maps: dict[str, np.ndarray] = {
        "state_novelty": counts.cell_means("state"),
        "conditional_action_novelty": counts.cell_means("conditional_action"),
        "state_action_novelty": counts.cell_means("state_action"),
    }
    info: dict = {}

    # termination improvement: options from the demonstrations, one task per goal
    goals = sorted(set(demos.goals))
    if cfg.ti_max_goals is not None and len(goals) > cfg.ti_max_goals:
        goals = sorted(rng.choice(goals, size=cfg.ti_max_goals, replace=False).tolist())
    table = OptionTable.from_trajectories(demos.cells, n, cfg.option_length)
    maps["termination_improvement"] = termination_improvement_map(table, goals, cfg.gamma)
    info["ti_goals"] = len(goals)

    # relative novelty over the demonstrations' state sequences
    nov = state_novelty(visit_counts(demos.cells, n), cfg.relative_novelty_exponent)
    total, num = np.zeros(n), np.zeros(n)
    for c in demos.cells:
        scores = relative_novelty_scores(c, nov, cfg.n_lag)
        ok = np.isfinite(scores)
        np.add.at(total, c[ok], scores[ok])
        np.add.at(num, c[ok], 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        maps["relative_novelty"] = np.where(num > 0, total / num, np.nan)

    # BPE skills learned on the demonstrations, segmenting fresh goal-reaching trajectories
    bpe = learn_bpe(demos.actions, 4, cfg.bpe_vocab_size)
    ends, visits = np.zeros(n), np.zeros(n)
    skill_lengths = []
    for c, a in zip(eval_demos.cells, eval_demos.actions):
        cuts = bpe.boundaries(a)
        np.add.at(visits, c[:-1], 1)
        np.add.at(ends, c[cuts], 1)
        if len(a):
            skill_lengths.append(len(a) / (len(cuts) + 1))
    with np.errstate(invalid="ignore", divide="ignore"):
        maps["bpe_terminations"] = np.where(visits > 0, ends / visits, np.nan)
    info["bpe_vocab_size"] = bpe.vocab_size
    info["bpe_mean_skill_length"] = float(np.mean(skill_lengths))

    # NBDI: decision points where chi(s,a) is in the top percentile of the data's transitions
    chi = np.concatenate([counts.score(c, a, "state_action") for c, a in zip(demos.cells, demos.actions)])
    cells = np.concatenate([c[:-1] for c in demos.cells])
    threshold = float(np.percentile(chi, cfg.percentile))
    flagged = chi >= threshold
    dp, tr = np.zeros(n), np.zeros(n)
    np.add.at(dp, cells, flagged.astype(float))
    np.add.at(tr, cells, 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        maps["nbdi_terminations"] = np.where(tr > 0, dp / tr, np.nan)
    info.update(nbdi_threshold=threshold, decision_point_fraction=float(flagged.mean()))
    walls = ~layout.free.ravel()
    for k in maps:
        maps[k] = np.where(walls, np.nan, maps[k])
    return maps, info


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    from ..analysis.heatmaps import percentile_ranks

    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3:
        return float("nan")
    ra, rb = percentile_ranks(a[ok]), percentile_ranks(b[ok])
    if ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


def top_cells(values: np.ndarray, k: int) -> list[int]:
    finite = np.flatnonzero(np.isfinite(values))
    order = finite[np.argsort(-values[finite], kind="mergesort")]
    return [int(c) for c in order[:k]]


def map_to_rows(layout: Layout, values: np.ndarray) -> list[list[Optional[float]]]:
    h, w = layout.shape
    v = values.reshape(h, w)
    return [[None if not np.isfinite(x) else float(x) for x in row] for row in v]


def run_grid_study(cfg: GridStudyConfig, out: str | Path, *, resume: bool = False,
                   overwrite: bool = False) -> dict:
    from ..analysis.heatmaps import save_panels
    from ..data.native import NativeWriter
    from ..io import write_json_atomic, write_text_atomic
    from ..runs import Run
    from ..seeding import derive_seed, seed_everything

    layout, layout_name = resolve_layout(cfg)
    regime = resolve_regime(cfg, layout)
    rng = seed_everything(cfg.seed)
    with Run(out, cfg, resume=resume, overwrite=overwrite) as run:
        out = run.path
        run.log(f"layout {layout_name} {layout.shape}, regime {regime}")
        demos = collect(layout, regime, cfg.trajectories, cfg.trajectories_per_goal, rng)
        eval_rng = np.random.default_rng(derive_seed(cfg.seed, "grid-study-eval"))
        per_goal = max(1, cfg.eval_trajectories // max(1, len(layout.goals)))
        eval_demos = collect(layout, regime, cfg.eval_trajectories, per_goal, eval_rng)
        run.log(f"{len(demos.actions)} demonstrations, {sum(len(a) for a in demos.actions)} transitions")
        with NativeWriter(out / "demonstrations.h5", attrs={"env": "nbdi/GridMaze-v0", "layout": list(layout.rows),
                                                             "regime": regime}) as w:
            for c, a, s, g in zip(demos.cells, demos.actions, demos.starts, demos.goals):
                rc = np.stack(np.divmod(c, layout.shape[1]), axis=1).astype(np.float32)
                w.append({"observations": rc[:-1], "actions": a, "cells": c[:-1]},
                         {"start": s, "goal": g}, {"observations": rc[-1], "cells": c[-1]})
        maps, info = compute_maps(layout, demos, eval_demos, cfg, rng)
        write_json_atomic(out / "maps.json", {
            "layout": list(layout.rows),
            "regime": regime,
            "trajectories": len(demos.actions),
            "maps": {k: map_to_rows(layout, maps[k]) for k in MAP_NAMES},
            "info": info,
        })
        degrees = cell_degrees(layout)
        ti = maps["termination_improvement"]
        lines = [f"grid study: layout {layout_name} {layout.shape[0]}x{layout.shape[1]}, regime {regime}, "
                 f"{len(demos.actions)} demonstrations, {sum(len(a) for a in demos.actions)} transitions",
                 f"NBDI threshold chi(s,a) >= {info['nbdi_threshold']:.4g} (percentile {cfg.percentile:g}): "
                 f"{100 * info['decision_point_fraction']:.1f}% of transitions are decision points",
                 f"termination improvement over {info['ti_goals']} goal(s); BPE vocabulary "
                 f"{info['bpe_vocab_size']}, mean skill length {info['bpe_mean_skill_length']:.2f}",
                 "cell kinds by free neighbours: 1 dead end, 2 corridor, 3+ junction", ""]
        for k in MAP_NAMES:
            top = top_cells(maps[k], cfg.top_k)
            junction_share = float(np.mean(degrees[top] >= 3)) if top else float("nan")
            rho = spearman(maps[k], ti)
            row = {"map": k, "defined_cells": int(np.isfinite(maps[k]).sum()),
                   "max": float(np.nanmax(maps[k])) if np.isfinite(maps[k]).any() else float("nan"),
                   "top_cells": " ".join(f"{layout.rc(c)[0]}:{layout.rc(c)[1]}" for c in top),
                   "top_junction_fraction": junction_share, "spearman_with_termination_improvement": rho}
            run.log_metrics(row)
            cells_txt = ", ".join(f"({layout.rc(c)[0]},{layout.rc(c)[1]}) {maps[k][c]:.3g} "
                                  f"[{_kind(degrees[c])}]" for c in top)
            lines.append(f"{TITLES[k]}: top {len(top)}: {cells_txt}")
            lines.append(f"    junction share of top cells {junction_share:.2f}; "
                         f"rank correlation with termination improvement {rho:.2f}")
        summary = "\n".join(lines) + "\n"
        write_text_atomic(out / "summary.txt", summary)
        plots = out / "plots"
        title = f"{layout_name}, {regime} regime, {len(demos.actions)} trajectories"
        save_panels(plots / "figure3.png", layout.rows, {
            TITLES[k]: maps[k] for k in ("termination_improvement", "conditional_action_novelty", "state_novelty")},
            suptitle=title)
        save_panels(plots / "baselines.png", layout.rows, {
            "NBDI: " + TITLES["conditional_action_novelty"]: maps["conditional_action_novelty"],
            "NBDI: " + TITLES["state_novelty"]: maps["state_novelty"],
            TITLES["nbdi_terminations"]: maps["nbdi_terminations"],
            TITLES["relative_novelty"]: maps["relative_novelty"],
            TITLES["bpe_terminations"]: maps["bpe_terminations"]}, suptitle=title)
        for k in MAP_NAMES:
            save_panels(plots / f"{k}.png", layout.rows, {TITLES[k]: maps[k]})
        run.log("done")
    return {"maps": maps, "info": info, "summary": summary, "layout": layout, "regime": regime}


def _kind(degree: int) -> str:
    return "dead end" if degree <= 1 else "corridor" if degree == 2 else "junction"


def add_commands(sub: argparse._SubParsersAction) -> None:
    from ..cli_args import add_config_arguments, add_run_arguments

    p = sub.add_parser(
        "grid-study", help="the discrete grid-maze study: novelty vs termination improvement",
        description="Paper section 4.2 / Figure 3 and the appendix baseline comparison, on a grid "
                    "maze with expert demonstrations: count-based novelties chi(s), chi(a|s), "
                    "chi(s,a), exact termination improvement, relative novelty, BPE skills and NBDI "
                    "decision points, as per-cell maps (DIR/maps.json), heatmaps (DIR/plots/) and a "
                    "summary (DIR/summary.txt). Default: the 8x8 maze with one start and three goals, "
                    "three demonstrations per goal.")
    p.add_argument("--layout", help="built-in layout (grid8, grid21) or a text file "
                                    "(# wall, . free, S start, G goal)")
    p.add_argument("--size", type=int, help="generate a random maze of this size instead (uses --seed)")
    p.add_argument("--seed", type=int)
    p.add_argument("--regime", choices=["fixed", "random"],
                   help="fixed: S to each G; random: random start and goal per trajectory "
                        "(default: fixed when the layout has S and G)")
    p.add_argument("--trajectories", type=int, help="random regime: number of demonstrations (default 100)")
    p.add_argument("--percentile", type=float,
                   help=f"NBDI decision-point percentile (default {GridStudyConfig.percentile:g})")
    p.add_argument("--out", required=True, metavar="DIR", help="run folder")
    add_config_arguments(p)
    add_run_arguments(p)
    p.set_defaults(func=cmd_grid_study)

    p = sub.add_parser(
        "grid-compare", help="rank correlation of each grid-study map between two runs",
        description="How robust is each map to the data? For two grid-study run folders on the same "
                    "layout (e.g. 100 vs 10,000 trajectories), print per map the rank correlation of "
                    "the two runs' values and the overlap of their top-10 cells.")
    p.add_argument("runs", nargs=2, metavar="RUN")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_grid_compare)


def compare_runs(run_a: str | Path, run_b: str | Path, top: int = 10) -> dict[str, dict[str, float]]:
    from ..config import ConfigError

    def load(run):
        path = Path(run) / "maps.json"
        try:
            return json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(f"{path}: cannot read grid-study maps ({exc})") from None

    a, b = load(run_a), load(run_b)
    if a["layout"] != b["layout"]:
        raise ConfigError(f"{run_a} and {run_b} are on different layouts")
    out = {}
    for k in MAP_NAMES:
        va = np.array(a["maps"][k], dtype=float).ravel()
        vb = np.array(b["maps"][k], dtype=float).ravel()
        ta, tb = set(top_cells(va, top)), set(top_cells(vb, top))
        out[k] = {"rank_correlation": spearman(va, vb), f"top{top}_overlap": len(ta & tb) / max(1, top)}
    return out


def cmd_grid_compare(args: argparse.Namespace) -> int:
    result = compare_runs(*args.runs)
    if args.json:
        print(json_line(result))
    else:
        print(f"{'map':<30} {'rank corr':>9} {'top-10 overlap':>15}")
        for k, v in result.items():
            print(f"{k:<30} {v['rank_correlation']:>9.2f} {v['top10_overlap']:>15.2f}")
    return 0


def cmd_grid_study(args: argparse.Namespace) -> int:
    from ..cli_args import config_from_args

    cfg = config_from_args(GridStudyConfig, args, {k: k for k in ("layout", "size", "seed", "regime",
                                                                   "trajectories", "percentile")})
    result = run_grid_study(cfg, args.out, resume=args.resume, overwrite=args.overwrite)
    print(result["summary"], end="")
    print(f"results in {args.out}/ (maps.json, summary.txt, plots/)", file=sys.stderr)
    return 0
