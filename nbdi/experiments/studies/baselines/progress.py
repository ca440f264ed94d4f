"""How far toward the goal each method's agents get on the unseen maze, where the success rates are
mostly zeros: sampled episodes of each finished rl run's final policy, and of each method's
starting policy (the zero-shot runs of :mod:`.zero_shot`), read by `nbdi behaviour`'s sampler
(``nbdi study baselines --only maze-readings`` writes docs/results/baselines/baselines_maze40_progress.md).

Progress of an episode: the share of the start's path distance to the goal (in maze cells) that
its closest cell covered, 1 at the goal. Final policies: EPISODES episodes (default 32) per seed,
mean +- 95 % CI over the seeds (Student t). Starting policies: 3 x EPISODES episodes of seed 0's
(every seed starts from the same policy). Each run's figures are kept in RUN/progress_N.json.
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch

from ....analysis.agent_pictures import sample_behaviour
from ....methods import METHODS
from ....runs import read_metrics
from ...report import ci_cell


def finished_runs(folder: Path) -> dict[str, list[Path]]:
    """``{method: [run, ...]}`` of the runs in ``folder`` that wrote their final policy."""
    import yaml

    found: dict[str, list[Path]] = {}
    for run in sorted(folder.glob("*_s*")):
        if not (run / "checkpoints" / "policy.pt").exists() or not read_metrics(run):
            continue
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        found.setdefault(cfg["method"], []).append(run)
    return found


def behaviour(run: Path, episodes: int) -> dict:
    """sample_behaviour's success and progress of ``run``, kept in RUN/progress_EPISODES.json (the
    sampler is seeded: a rerun of the table samples only the runs finished since)."""
    import json

    from nbdi.io import write_json_atomic

    cache = run / f"progress_{episodes}.json"
    if cache.exists():
        return json.loads(cache.read_text())
    res = sample_behaviour(run, episodes=episodes, envs=8)
    out = {"success": res["success"], "progress": res["progress"], "episode_progress": res["episode_progress"]}
    write_json_atomic(cache, out)
    return out


def main(root: Path, episodes: int = 32) -> None:
    """Print the page for the baselines pipeline in ``root`` (and its ``ROOT_zero_shot`` runs)."""
    torch.set_num_threads(1)
    trained = finished_runs(root / "rl")
    starting = finished_runs(Path(f"{root}_zero_shot"))
    print("## Progress toward the goal on the unseen maze (sampled choices)\n")
    print(f"`nbdi study baselines --only maze-readings`. Progress: the share of the start's path "
          "distance to the goal that the episode's closest cell covered (1 at the goal). Final policies: "
          f"{episodes} episodes per seed, mean +- 95 % CI over seeds; starting policies (before any update, "
          f"the same for every seed): {3 * episodes} episodes.\n")
    print("| method | starting policy: success | progress | final policy: seeds (budget) | success | progress |")
    print("|---|---|---|---|---|---|")
    for m in METHODS:
        if m not in trained and m not in starting:
            continue
        cells = ["-", "-"]
        if m in starting:
            s = behaviour(starting[m][0], 3 * episodes)
            cells = [f"{s['success']:.2f}", f"{s['progress']:.2f}"]
        final = ["0", "-", "-"]
        if m in trained:
            res = [behaviour(r, episodes) for r in trained[m]]
            steps = {int(float(read_metrics(r)[-1]["env_steps"])) for r in trained[m]}
            final = [f"{len(res)} ({'/'.join(f'{k // 1000}k' for k in sorted(steps))})",
                     ci_cell([r["success"] for r in res]), ci_cell([r["progress"] for r in res])]
        print(f"| {METHODS[m].label} | {' | '.join(cells)} | {' | '.join(final)} |")
        sys.stdout.flush()

