"""The rl stages of a pipeline on the local backend and on a local Ray instance, side by side.

  python benchmarks/bench_pipeline_backends.py --from runs/maze_baselines   # ~2.5 hours on 2 cores

Each backend gets a fresh folder (OUT/local, OUT/ray) holding a copy of the upstream stages of a
finished pipeline (``--from``: its data, novelty model, labels and skill models, with their
stage records pointed at the copy), so that only the rl stages of ``--config`` run, the same
stages on both. Prints each backend's wall time, the sum of its stages' own times, and the ratio.
``--from`` must have run the config's upstream sections (configs/maze_baselines.yaml shares
configs/maze_results.yaml's collect, novelty, label and skills sections: its stages are reused).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

UPSTREAM = ("collect", "novelty", "label", "skills_nbdi", "skills_spirl")
FOLDERS = ("data.h5", "data.collect", "novelty", "skills_nbdi", "skills_spirl")


def prepare(src: Path, dst: Path) -> None:
    """``dst``: the upstream outputs of ``src``, its stage records rewritten to name ``dst``."""
    if dst.exists():
        shutil.rmtree(dst)
    (dst / "stages").mkdir(parents=True)
    for name in FOLDERS:
        p = src / name
        if p.is_dir():
            shutil.copytree(p, dst / name)
        elif p.exists():
            shutil.copy2(p, dst / name)
    for stage in UPSTREAM:
        rec_path = src / "stages" / f"{stage}.json"
        if not rec_path.exists():
            raise SystemExit(f"{rec_path}: missing; --from must have finished the upstream stage {stage}")
        text = rec_path.read_text().replace(str(src), str(dst))
        (dst / "stages" / f"{stage}.json").write_text(text)
    (dst / "configs").mkdir()
    for stage in UPSTREAM:
        cfg = src / "configs" / f"{stage}.yaml"
        if cfg.exists():
            (dst / "configs" / cfg.name).write_text(cfg.read_text().replace(str(src), str(dst)))


def run(config: str, out: Path, backend: str, nbdi: str) -> dict:
    argv = [nbdi, "pipeline", config, "--out", str(out)] + (["--backend", "ray"] if backend == "ray" else [])
    t0 = time.time()
    proc = subprocess.run(argv, stdout=subprocess.PIPE, stderr=(out / "pipeline.log").open("w"), text=True)
    wall = time.time() - t0
    if proc.returncode:
        raise SystemExit(f"{' '.join(argv)} failed ({proc.returncode}); see {out}/pipeline.log")
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    return {"wall": wall, "ran": summary.get("ran", {}), "reused": summary.get("reused", [])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--from", dest="src", required=True, help="a finished pipeline folder with the upstream stages")
    ap.add_argument("--config", default="configs/maze_results.yaml")
    ap.add_argument("--out", default="runs/backend_timing")
    ap.add_argument("--backends", nargs="+", default=["local", "ray"], choices=["local", "ray"])
    ap.add_argument("--nbdi", default=str(Path(sys.executable).with_name("nbdi")))
    args = ap.parse_args()
    results = {}
    for backend in args.backends:
        out = Path(args.out) / backend
        prepare(Path(args.src), out)
        res = run(args.config, out, backend, args.nbdi)
        if any(not name.startswith("rl_") for name in res["ran"]):
            print(f"{backend}: ran upstream stages too ({sorted(n for n in res['ran'] if not n.startswith('rl_'))}):"
                  " --from does not match the config", file=sys.stderr)
        results[backend] = res
        print(f"{backend}: {len(res['ran'])} stages, wall {res['wall']:.0f} s, stages' own time "
              f"{sum(res['ran'].values()):.0f} s", flush=True)
    if len(results) == 2:
        print(f"ray / local wall time: {results['ray']['wall'] / results['local']['wall']:.3f}")
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "timing.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
