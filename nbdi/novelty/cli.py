"""``nbdi novelty``: fit the state-action novelty module, score transitions, label decision
points and segment skills, and draw the paper's Figure 2."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..io import json_line


def add_commands(sub: argparse._SubParsersAction) -> None:
    from ..cli_args import add_config_arguments, add_group, add_run_arguments
    from .labels import SEGMENTATIONS, LabelConfig

    defaults = LabelConfig()  # the labelling defaults the help names

    gsub = add_group(sub, "novelty", help="state-action novelty (ICM): fit, score, label, show",
                     description="The state-action novelty module (ICM): its forward-prediction "
                                 "error is the novelty chi(s, a); transitions above a percentile "
                                 "threshold are decision points, where skills are cut.")

    p = gsub.add_parser("fit", help="train the ICM (and the chi(s) network) on a dataset",
                        description="Train the ICM on PATH with an episode-wise train/validation split, "
                                    "early stopping on the validation loss, checkpoints (resumable with "
                                    "--resume), then distil the state-novelty network chi(s). Paper "
                                    "sizes per environment family come from --set preset=maze|kitchen|"
                                    "stacking (auto: maze when the data has views).")
    p.add_argument("--data", required=True, metavar="PATH")
    p.add_argument("--out", required=True, metavar="RUN", help="run folder")
    p.add_argument("--obs", choices=["state", "image", "both", "auto"],
                   help="what the encoder reads (default auto: image+state when the data has views)")
    p.add_argument("--steps", type=int, help="maximum training steps (default 20000)")
    p.add_argument("--seed", type=int)
    add_config_arguments(p)
    add_run_arguments(p)
    p.set_defaults(func=cmd_fit)

    measure_help = ("state_action: chi(s,a) (NBDI); state: chi(s), the distilled state novelty; "
                    "conditional_action: chi(s,a)/chi(s); relative_state: Simsek & Barto's relative novelty "
                    "of chi(s) along each episode (the mean over the next 10 states / the previous 10)")
    p = gsub.add_parser("score", help="per-transition novelty for every episode of a dataset",
                        description="Score every transition of PATH with a trained model and write the "
                                    "per-step novelty (NaN where a step has no successor) to FILE.")
    _model_data_measure(p, measure_help)
    p.add_argument("--out", metavar="FILE", help="output .h5 (default RUN/scores.h5)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=cmd_score)

    p = gsub.add_parser("label", help="decision points and skill segmentation",
                        description="Mark decision points (novelty >= threshold; the threshold is a "
                                    "percentile of the data's novelty, or absolute) and segment skills: "
                                    "a skill ends just before the next decision point or after H steps. "
                                    "Writes per-step termination labels for the skill model.")
    _model_data_measure(p, measure_help)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--percentile", type=float,
                   help=f"threshold at this percentile of the novelty (default {defaults.percentile:g})")
    g.add_argument("--threshold", type=float, help="absolute threshold")
    p.add_argument("--max-skill-length", type=int, help=f"H (default {defaults.max_skill_length})")
    p.add_argument("--segmentation", choices=list(SEGMENTATIONS),
                   help="threshold: cut at decision points; cumsum: cut once the running novelty sum "
                        f"reaches the threshold (default {defaults.segmentation})")
    p.add_argument("--out", metavar="FILE", help="labels .h5 (default RUN/labels.h5)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_label)

    p = gsub.add_parser("show", help="pictures: extreme transitions, novelty along trajectories, maps",
                        description="The paper's Figure 2: the three highest- and lowest-novelty "
                                    "transitions with their views, novelty along 25 random trajectories, "
                                    "novelty over positions and, for nbdi maze data, the mean novelty per "
                                    "maze cell.")
    p.add_argument("--model", required=True, metavar="RUN")
    p.add_argument("--data", required=True, metavar="PATH")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_show)


def _model_data_measure(p, measure_help: str) -> None:
    from .labels import MEASURES

    p.add_argument("--model", required=True, metavar="RUN")
    p.add_argument("--data", required=True, metavar="PATH")
    p.add_argument("--measure", default="state_action", choices=list(MEASURES),
                   help=measure_help)


def cmd_fit(args: argparse.Namespace) -> int:
    from ..cli_args import config_from_args
    from .train import NoveltyFitConfig, fit_novelty

    cfg = config_from_args(NoveltyFitConfig, args, {"obs": "icm.obs", "steps": "steps", "seed": "seed"},
                           extra=(f"data={args.data}",))
    summary = fit_novelty(cfg, args.out, resume=args.resume, overwrite=args.overwrite)
    print(json_line(summary))
    return 0


def _score(args, measure):
    from ..data import load_dataset
    from .train import NoveltyModel

    model = NoveltyModel.load(args.model)
    ds = load_dataset(args.data)
    novelty = model.score(ds, measure, progress=True)
    return model, ds, novelty


def cmd_score(args: argparse.Namespace) -> int:
    import numpy as np

    from ..defaults import DECISION_PERCENTILE
    from .io import write_scores

    model, ds, novelty = _score(args, args.measure)
    finite = novelty[np.isfinite(novelty)]
    summary = {"measure": args.measure, "transitions": int(len(novelty)), "scored": int(len(finite)),
               "mean": float(finite.mean()), "percentiles": {f"{p:g}": float(np.percentile(finite, p))
                                                             for p in sorted({50, 90, DECISION_PERCENTILE, 99})}}
    out = Path(args.out) if args.out else Path(args.model) / "scores.h5"
    write_scores(out, novelty, ds.starts, ds.lengths, summary, args.data, args.model)
    summary["path"] = str(out)
    print(json_line(summary) if args.json else
          f"wrote {out}: {summary['scored']} of {summary['transitions']} transitions scored, "
          f"median {summary['percentiles']['50']:.4g}, {DECISION_PERCENTILE:g}th percentile "
          f"{summary['percentiles'][f'{DECISION_PERCENTILE:g}']:.4g}")
    return 0


def cmd_label(args: argparse.Namespace) -> int:
    from .io import write_labels
    from .labels import LabelConfig, label_decision_points

    given = {"percentile": args.percentile, "threshold": args.threshold, "max_skill_length": args.max_skill_length,
             "segmentation": args.segmentation}
    cfg = LabelConfig(**{k: v for k, v in given.items() if v is not None})
    model, ds, novelty = _score(args, args.measure)
    seg, summary = label_decision_points(novelty, ds.starts, ds.lengths, cfg, args.measure)
    threshold, percentile, h = summary["threshold"], summary["percentile"], cfg.max_skill_length
    out = Path(args.out) if args.out else Path(args.model) / "labels.h5"
    write_labels(out, novelty, ds.starts, ds.lengths, seg, summary, args.data, args.model)
    summary["path"] = str(out)
    from ..io import write_json_atomic

    write_json_atomic(out.with_suffix(".json"), summary)
    if args.json:
        print(json_line(summary))
    else:
        b = summary["skill_length_bins"]
        print(f"threshold {threshold:.4g}" + (f" (percentile {percentile:g})" if percentile is not None else "")
              + f": {summary['decision_point_fraction']:.1%} of transitions are decision points; "
              f"{summary['skills']} skills, mean length {summary['mean_skill_length']:.1f}, "
              f"{summary['skills_shorter_than_H']:.1%} shorter than H={h} "
              f"(1-10: {b['1-10']:.1%}, 11-20: {b['11-20']:.1%}, 21-30: {b['21-30']:.1%}); wrote {out}")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from ..analysis.novelty_pictures import novelty_figures
    from ..data import load_dataset
    from .train import NoveltyModel

    model = NoveltyModel.load(args.model)
    ds = load_dataset(args.data)
    paths = novelty_figures(model, ds, args.out, seed=args.seed)
    for p in paths:
        print(f"wrote {p}", file=sys.stderr)
    return 0
