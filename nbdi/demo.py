"""``nbdi demo``: the README's main job, on built-in data (nothing to download).

Until the later stages land it runs the most complete things that exist: the discrete grid-maze
study (count novelties vs exact termination improvement, paper Figure 3) and the dataset layer on
the built-in T-junction dataset (write, inspect, sample window batches into a run folder), and
collects 50 PointMaze expert episodes and draws the 40x40 downstream maze.
"""

from __future__ import annotations

import sys
from pathlib import Path


def add_commands(sub) -> None:
    p = sub.add_parser("demo", help="run the main job end to end on built-in data",
                       description="Run nbdi end to end on built-in data (no downloads) and print a "
                                   "summary. Results go to --out.")
    p.add_argument("--out", default="runs/demo", metavar="DIR", help="output folder (default runs/demo)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_demo)


def cmd_demo(args) -> int:
    from .cli import main as nbdi_main
    from .data.cli import format_summary
    from .data.native import save_dataset
    from .data.synthetic import make_t_junction_dataset
    from .data import load_dataset

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data_path = out / "t_junction.h5"
    save_dataset(make_t_junction_dataset(200, args.seed, images=True), data_path)
    ds = load_dataset(data_path)
    print(format_summary(ds.describe()))
    ds.close()
    rc = nbdi_main(["data", "sample", str(data_path), "--out", str(out / "sample_run"), "--overwrite",
                    "--seed", str(args.seed), "--batches", "50"])
    print()
    rc = rc or nbdi_main(["grid-study", "--out", str(out / "grid_study"), "--overwrite",
                          "--seed", str(args.seed)])
    print()
    maze_data = out / "maze_demos.h5"
    rc = rc or nbdi_main(["collect", "maze", "--episodes", "50", "--seed", str(args.seed), "--out",
                          str(maze_data), "--force"])
    rc = rc or nbdi_main(["maze", "render", "--maze", "maze40", "--out", str(out / "maze40.png")])
    print(f"demo results in {out}/ (grid study figures: {out}/grid_study/plots/)", file=sys.stderr)
    return rc
