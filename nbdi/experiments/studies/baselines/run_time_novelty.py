"""How often the ICM scores a transition at or above the decision-point threshold at run time on the
unseen maze: the rule NBDI-NoTermDistr ends its skills with (and SAC+Novelty's bonus is in units of).
(``nbdi study baselines --only maze-readings`` writes docs/results/baselines/baselines_maze40_run_time_novelty.md.)

Rows: the demonstrations the threshold was set on (their label stage's share), the scripted expert
that collected them, run on ENV (default nbdi/Maze40-v0) for EPISODES episodes (default 8), uniform
random actions for as many episodes of 500 steps, and the executed skills of the pipeline's
NBDI-NoTermDistr runs (SPiRL's skills at H = 30, ended by that rule) in their first log row, before
any update (the prior's choices), and in their last.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from .... import envs  # noqa: F401  (registers nbdi/Maze40-v0)
from ....collect.maze import MazeCollectConfig
from ....collect.maze_expert import MazeExpert
from ....novelty.train import NoveltyModel


def rollout_scores(model: NoveltyModel, env: gym.Env, episodes: int, expert: bool, max_steps: int) -> np.ndarray:
    """chi(s, a) of every transition of ``episodes`` episodes, scored as `nbdi rl` scores them."""
    u = env.unwrapped
    rng = np.random.default_rng(0)
    scores = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=ep)
        policy = MazeExpert(u.layout, noise=MazeCollectConfig().noise)
        policy.reset(u.goal_xy, u.goal_rc)
        rows = []
        for _ in range(max_steps):
            a = policy.act(obs["state"], rng) if expert else rng.uniform(-1.0, 1.0, env.action_space.shape)
            nxt, _, term, trunc, _ = env.step(a)
            rows.append((obs["state"], a, nxt["state"], obs["view"], nxt["view"]))
            obs = nxt
            if term or trunc:
                break
        s, a, s2, v, v2 = (np.asarray(x) for x in zip(*rows))
        scores.append(model.score_transitions(s, a, s2, v, v2))
    return np.concatenate(scores)


def _row(name: str, chi: np.ndarray, threshold: float) -> str:
    q = np.quantile(chi, [0.1, 0.5, 0.9]) / threshold
    return (f"| {name} | {len(chi):,} | {(chi >= threshold).mean():.1%} | "
            + " / ".join(f"{v:.2f}" for v in q) + " |")


def _skill_rows(root: Path) -> list[str]:
    rows = []
    for run in sorted((root / "rl").glob("nbdi-notermdistr_*_s*")):
        with open(run / "metrics.csv", newline="") as f:
            log = [r for r in csv.DictReader(f) if r["skill_len_mean"] not in ("", "nan")]
        picks = [(log[0], "before any update")] + ([(log[-1], "last")] if len(log) > 1 else []) if log else []
        for r, when in picks:
            rows.append(f"| {run.name} | {int(float(r['env_steps'])):,} ({when}) | {float(r['skill_len_mean']):.1f} "
                        f"| {float(r['skill_len_1_5']):.0%} | {float(r['skill_len_30_30']):.0%} |")
    return rows


def main(root: Path, env_id: str = "nbdi/Maze40-v0", episodes: int = 8) -> None:
    """Print the page for the baselines pipeline in ``root`` (its novelty module and labels)."""
    torch.set_num_threads(1)
    labels = json.loads((root / "novelty" / "labels.json").read_text())
    threshold = float(labels["threshold"])
    model = NoveltyModel.load(root / "novelty")
    env = gym.make(env_id)
    print(f"## The ICM at run time on {env_id}\n")
    print(f"Threshold: chi(s, a) = {threshold:.4g}, the {labels['percentile']:g}th percentile of the "
          "demonstrations' transitions (NBDI's labels).\n")
    print("| transitions | n | at or above the threshold | chi / threshold at the 10th / 50th / 90th percentile |")
    print("|---|---|---|---|")
    print(f"| the demonstrations (20 random 20x20 mazes) | - | {labels['decision_point_fraction']:.1%} | - |")
    print(_row(f"the same expert on {env_id}, {episodes} episodes", rollout_scores(model, env, episodes, True, 2000),
               threshold))
    print(_row(f"uniform random actions on {env_id}, {episodes} x 500 steps",
               rollout_scores(model, env, episodes, False, 500), threshold))
    skills = _skill_rows(root)
    if skills:
        print("\nNBDI-NoTermDistr's executed skills (SPiRL's at H = 30, each ended at the first transition at or "
              "above the threshold):\n")
        print("| run | env steps | mean skill length | 1-5 steps | 30 steps (H) |")
        print("|---|---|---|---|---|")
        print("\n".join(skills))

