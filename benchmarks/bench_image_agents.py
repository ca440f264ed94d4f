"""Image agents on the 40x40 maze, side by side in one run on this CPU: the real `nbdi rl` loop
(8 environments, rollouts, replay, updates) with the critic reading the views (``sac.critic_obs:
views``, every agent before issue 53's item 2) against the default (``auto``: the state alone on the
maze, as SPiRL's maze critics; flat SAC's own policy too, so flat SAC reads no views at all and
takes the vector update).

  python benchmarks/bench_image_agents.py [--flat-steps 6000] [--skill-steps 12000] [--repeats 2]

Agents: flat SAC (one update per lock-step of the 8 environments, the results configs' rate) and
SPiRL's skills at H 10 (one update per choice; the short-skill methods' cost per env step). The
skill model is a SPiRL fit of 20 steps on 40 collected maze episodes: its weights do not change the
cost of a step, and its skills run their fixed 10 steps. Each run's steady state is read from its
metrics rows between the first row after ``learning_starts`` (the compiled update's compile falls
before it) and the last; the variants alternate, ``--repeats`` times, and the median is kept.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import torch

from nbdi.collect.maze import MazeCollectConfig, collect_maze
from nbdi.rl.sac import SACConfig
from nbdi.rl.train import RLConfig, train_rl
from nbdi.runs import read_metrics
from nbdi.skills.model import SkillModelConfig
from nbdi.skills.train import SkillFitConfig, fit_skills

TARGET = 3.0  # issue 53: env steps/s of flat SAC and the short-skill methods on maze views


def steady_steps_per_s(run: Path, learning_starts: int) -> float:
    """Env steps/s between the first metrics row past ``learning_starts`` and the last."""
    rows = [r for r in read_metrics(run) if int(float(r["env_steps"])) > learning_starts]
    elapsed = [int(float(r["env_steps"])) / float(r["env_steps_per_s"]) for r in rows]
    steps = [int(float(r["env_steps"])) for r in rows]
    return (steps[-1] - steps[0]) / (elapsed[-1] - elapsed[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--flat-steps", type=int, default=6000)
    ap.add_argument("--skill-steps", type=int, default=12000)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        collect_maze(MazeCollectConfig(episodes=40, workers=1), root / "maze.h5", progress=False)
        fit_skills(SkillFitConfig(data=str(root / "maze.h5"), mode="spirl", epochs=1, steps_per_epoch=20,
                                  batch_size=32, model=SkillModelConfig(precision="fp32")), root / "spirl",
                   progress=False)
        agents = {"flat SAC": dict(method="sac", steps=args.flat_steps, learning_starts=1000, updates_per_choice=0.125),
                  "SPiRL, H 10": dict(method="spirl", skills=str(root / "spirl"), steps=args.skill_steps,
                                      learning_starts=2000)}
        rates: dict[tuple[str, str], list[float]] = {}
        for _ in range(args.repeats):
            for agent, kw in agents.items():
                for critic_obs in ("views", "auto"):
                    run = root / f"{agent}_{critic_obs}".replace(" ", "_").replace(",", "")
                    cfg = RLConfig(env="nbdi/Maze40-v0", envs=8, log_interval=1000, eval_interval=10**9,
                                   checkpoint_interval=10**9, sac=SACConfig(critic_obs=critic_obs), **kw)
                    train_rl(cfg, run, overwrite=True, progress=False)
                    rates.setdefault((agent, critic_obs), []).append(steady_steps_per_s(run, kw["learning_starts"]))
    print("env steps/s on nbdi/Maze40-v0, 8 environments, steady state (median of the repeats):")
    ratios = {}
    for agent in agents:
        before, after = (float(np.median(rates[(agent, v)])) for v in ("views", "auto"))
        ratios[agent] = after / before
        each = ", ".join(f"{r:.0f}" for v in ("views", "auto") for r in rates[(agent, v)])
        print(f"  {agent:12s} critic on the views {before:7.0f}   default (state on the maze) {after:7.0f}   "
              f"{after / before:.2f}x   (runs: {each})")
    for agent, ratio in ratios.items():
        name = "image-agents-flat" if agent == "flat SAC" else "image-agents-short-skills"
        print(f"target {name} measured {ratio:.2f} required {TARGET:.1f} {'ok' if ratio >= TARGET else 'short'} "
              f"({agent}: env steps/s, the default against the critic on the views)")


if __name__ == "__main__":
    main()
