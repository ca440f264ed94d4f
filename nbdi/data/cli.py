"""``nbdi data``: look at, convert, sample and generate demonstration datasets."""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from typing import Optional

from ..defaults import MAX_SKILL_LENGTH
from ..io import json_line

FORMAT_HELP = ("input format; detected when omitted: native (nbdi .h5), d4rl (flat HDF5), "
               "spirl (rollout folder), minari (dataset folder or minari:<id>)")


@dataclass
class SampleConfig:
    """``nbdi data sample``: draw window batches, log per-batch statistics."""

    data: str = ""
    batch_size: int = 128
    length: int = MAX_SKILL_LENGTH + 1  # the skill horizon H plus the state after it
    min_length: Optional[int] = None  # None: fixed-length windows; else variable, padded
    batches: int = 100
    seed: int = 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    from ..cli_args import add_config_arguments, add_group, add_run_arguments

    gsub = add_group(sub, "data", help="inspect, convert, sample and generate demonstration data",
                     description="Demonstration datasets: inspect, convert to nbdi's native "
                                 "HDF5 format, sample windows, generate synthetic data.")

    p = gsub.add_parser("inspect", help="summarise a dataset (format, episodes, keys, lengths)",
                        description="Detect the format of PATH, validate it, and print the number of "
                                    "episodes and transitions (steps), per-key shape and dtype, and "
                                    "episode length min/mean/max.")
    p.add_argument("path", metavar="PATH", help="dataset file or folder, or minari:<id>")
    p.add_argument("--format", help=FORMAT_HELP)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.set_defaults(func=cmd_inspect)

    p = gsub.add_parser("convert", help="convert any supported format to nbdi's native HDF5, or to Minari",
                        description="Stream SRC (any supported format) into the native HDF5 file DST, "
                                    "episode by episode (so data larger than RAM converts), then "
                                    "validate it. DST appears only once complete. With --to minari, DST "
                                    "is a Minari dataset folder written with Minari's own writer, which "
                                    "minari.load_dataset opens (MINARI_DATASETS_PATH=DST's parent) and "
                                    "other tools read: observations are Minari's 'observation' (with "
                                    "images, a Dict observation), per-step extras are infos, per-episode "
                                    "metadata the episode's options, images lossless.")
    p.add_argument("src", metavar="SRC")
    p.add_argument("dst", metavar="DST", help="output .h5 file (--to native) or dataset folder (--to minari)")
    p.add_argument("--format", help=FORMAT_HELP)
    p.add_argument("--to", default="native", choices=["native", "minari"],
                   help="output format (default native)")
    p.add_argument("--dataset-id", metavar="ID",
                   help="--to minari: the dataset id, NAME-vN or NAMESPACE/NAME-vN (default: DST's folder name, "
                        "e.g. runs/minari/maze-v0 -> maze-v0)")
    p.add_argument("--compression", default="lzf", choices=["lzf", "gzip", "none"],
                   help="compression of image arrays (default lzf: fast to decode; --to native)")
    p.add_argument("--state", choices=["kitchen30"],
                   help="map the observations on the way: kitchen30 = the paper's 30-d kitchen state (robot "
                        "and object joint positions) from D4RL kitchen files (60-d) or FrankaKitchen-v1 / "
                        "Minari D4RL/kitchen data (59-d); the originals stay as observations_original")
    p.add_argument("--overwrite", "--force", dest="overwrite", action="store_true",
                   help="replace DST if it exists (--force: the same)")
    p.set_defaults(func=cmd_convert)

    p = gsub.add_parser("sample", help="draw window batches and log their statistics to a run folder",
                        description="Draw batches of random windows (what a skill model trains on) and "
                                    "write per-batch statistics to RUN/metrics.csv: a quick check of "
                                    "what the sampler feeds a model, and of seeding.")
    p.add_argument("path", metavar="PATH")
    p.add_argument("--out", required=True, metavar="RUN", help="run folder")
    p.add_argument("--batch-size", type=int)
    p.add_argument("--length", type=int, help="window length (default 31)")
    p.add_argument("--min-length", type=int, help="variable-length windows of at least this many steps")
    p.add_argument("--batches", type=int)
    p.add_argument("--seed", type=int)
    add_config_arguments(p)
    add_run_arguments(p)
    p.set_defaults(func=cmd_sample)

    p = gsub.add_parser("synthetic", help="write the built-in T-junction demonstration dataset",
                        description="Write the built-in synthetic T-junction dataset (a corridor that "
                                    "splits left/right: one known decision point) in native format.")
    p.add_argument("--out", required=True, metavar="FILE", help="output .h5 file")
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--images", action="store_true", help="add 32x32 RGB top-down views")
    p.set_defaults(func=cmd_synthetic)


def format_summary(info: dict) -> str:
    lines = [f"format:       {info['format']}",
             f"episodes:     {info['episodes']}",
             f"transitions:  {info['transitions']} (steps)",
             "episode length: min {min} / mean {mean:.1f} / max {max}".format(**info["episode_length"]),
             "keys:"]
    width = max(len(k) for k in info["keys"])
    for k, v in info["keys"].items():
        lines.append(f"  {k:<{width}}  {str(tuple(v['shape'])):<20} {v['dtype']}")
    if info.get("final"):
        lines.append("final observations (one per episode):")
        for k, v in info["final"].items():
            lines.append(f"  {k:<{width}}  {str(tuple(v['shape'])):<20} {v['dtype']}")
    for k in ("converted_from", "skipped_keys"):
        if info.get(k):
            lines.append(f"{k}: {info[k]}")
    return "\n".join(lines)


def cmd_inspect(args: argparse.Namespace) -> int:
    from . import load_dataset

    ds = load_dataset(args.path, args.format, lazy=True)
    info = ds.describe()
    for k in ("converted_from", "skipped_keys"):
        if ds.attrs.get(k):
            info[k] = ds.attrs[k]
    ds.close()
    print(json_line(info) if args.json else format_summary(info))
    return 0


def cmd_convert(args: argparse.Namespace) -> int:
    from pathlib import Path

    from . import convert, load_dataset
    from .errors import DatasetError

    if args.to == "minari":
        from .formats.minari_writer import write_minari

        if args.state is not None:
            raise DatasetError("--state maps observations into nbdi's format; it does not apply to --to minari",
                               path=args.dst)
        dst = write_minari(args.src, args.dst, dataset_id=args.dataset_id, format=args.format,
                           overwrite=args.overwrite, progress=True)
        info = load_dataset(str(dst), "minari").describe()
        dataset_id = args.dataset_id or dst.name
        opens = (f"MINARI_DATASETS_PATH={dst.parent} and minari.load_dataset('{dataset_id}')"
                 if dst.name == dataset_id.split("/")[-1] and "/" not in dataset_id
                 else f"minari.MinariDataset('{dst / 'data'}')")
        print(f"wrote {dst} (Minari dataset '{dataset_id}'): {info['episodes']} episodes, "
              f"{info['transitions']} transitions; open it with {opens}")
        return 0
    if args.dataset_id is not None:
        raise DatasetError("--dataset-id names a Minari dataset: add --to minari", path=args.dst)
    if Path(args.dst).is_dir():
        raise DatasetError("is a folder; the output is a file (e.g. DST/data.h5)", path=args.dst)
    if Path(args.dst).exists() and not args.overwrite:
        raise DatasetError("output exists; pass --overwrite to replace it", path=args.dst)
    ds = convert(args.src, args.dst, args.format,
                 compression=None if args.compression == "none" else args.compression, progress=True,
                 state=args.state)
    info = ds.describe()
    ds.close()
    print(f"wrote {args.dst}: {info['episodes']} episodes, {info['transitions']} transitions")
    return 0


def cmd_synthetic(args: argparse.Namespace) -> int:
    from .native import save_dataset
    from .synthetic import make_t_junction_dataset

    ds = make_t_junction_dataset(args.episodes, args.seed, images=args.images)
    save_dataset(ds, args.out, progress=True)
    print(f"wrote {args.out}: {ds.num_episodes} episodes, {ds.num_transitions} transitions")
    return 0


def cmd_sample(args: argparse.Namespace) -> int:
    import numpy as np

    from ..cli_args import config_from_args
    from ..progress import progress_bar
    from ..runs import Run
    from ..seeding import seed_everything
    from . import load_dataset

    cfg = config_from_args(SampleConfig, args, {k: k for k in ("batch_size", "length", "min_length", "batches",
                                                                "seed")}, extra=(f"data={args.path}",))
    ds = load_dataset(cfg.data)
    rng = seed_everything(cfg.seed)
    keys = [k for k in ("observations", "actions") if k in ds]
    with Run(args.out, cfg, resume=args.resume, overwrite=args.overwrite) as run:
        run.log(f"sampling {cfg.batches} batches of {cfg.batch_size} x {cfg.length} from {cfg.data}")
        for i in progress_bar(range(cfg.batches), desc="sampling", unit="batch"):
            b = ds.sample_windows(rng, cfg.batch_size, cfg.length, keys=keys, min_length=cfg.min_length)
            m = b["mask"]
            row = {"batch": i, "valid_fraction": float(m.mean()),
                   "episodes_seen": int(len(np.unique(b["episode"])))}
            for k in keys:
                row[f"{k}_mean"] = float(b[k][m].mean())
                row[f"{k}_std"] = float(b[k][m].std())
            run.log_metrics(row)
        run.log("done")
    ds.close()
    print(f"wrote {args.out}/metrics.csv ({cfg.batches} batches)", file=sys.stderr)
    return 0
