"""``nbdi behaviour RUN... --out DIR``: where trained maze agents go and where their skills end
(the paper's Figure 5): visitation and termination heatmaps over the maze's cells from sampled
trajectories of each run's final policy.

"Terminations" are the cells where a skill ended before the episode did: by the termination
head (NBDI) or at the horizon H (SPiRL, and NBDI skills that ran the full H). "Progress" is each
episode's share of the start's path distance to the goal that its closest cell covered (1 at the
goal), a graded reading of runs whose success is all zeros.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def sample_behaviour(run: str | Path, episodes: int = 100, envs: int = 10, seed: int = 12345) -> dict:
    """Visits, skill ends, success and progress of ``episodes`` sampled episodes of ``run``'s final
    policy; ``seed`` fixes the episodes and the policy's samples (the same call, the same answer)."""
    import torch

    with torch.random.fork_rng(devices=[]):  # the caller's torch stream is left as it was
        torch.manual_seed(seed)
        return _sample_behaviour(Path(run), episodes, envs, seed)


def _sample_behaviour(run: Path, episodes: int, envs: int, seed: int) -> dict:
    from ..checkpoints import load_checkpoint
    from ..config import load_config
    from ..envs.maze_view import xy_to_uv
    from ..rl.collector import EnvBatch, SMDPCollector
    from ..rl.train import Learner, RLConfig, make_env_fn

    cfg = load_config(RLConfig, run / "config.yaml")
    policy = run / "checkpoints" / "policy.pt"
    if not policy.exists():
        raise ValueError(f"{run}: no final policy (checkpoints/policy.pt); finish the run with `nbdi rl --resume`")
    cfg.envs, cfg.eval_episodes, cfg.steps = envs, 1, envs
    learner = Learner(cfg)
    learner.sac.actor.load_state_dict(load_checkpoint(policy)["actor"])
    batch = EnvBatch(make_env_fn(cfg), envs, seed)
    base = batch.envs[0].unwrapped
    if not hasattr(base, "layout"):
        raise ValueError(f"{cfg.env}: not a maze environment (no layout to draw on)")
    layout = base.layout
    h, w = layout.shape
    col = SMDPCollector(batch, learner.executor, horizon=learner.horizon, gamma=learner.sac.gamma,
                        choice_dim=learner.collector.choice.shape[1], preprocess=learner.preprocess,
                        sample_termination=cfg.sample_termination, rng=np.random.default_rng(seed))
    col.reset()
    visits = np.zeros((h, w))
    ends = np.zeros((h, w))
    finished = np.zeros(envs, int)
    per_env = -(-episodes // envs)
    counted: list[float] = []  # success of each counted episode
    # progress of each counted episode: the share of the start's path distance to the goal (in
    # cells) that its closest cell covered, 1 at the goal: a graded reading where few episodes succeed
    progress: list[float] = []
    start_d, best_d = np.full(envs, -1.0), np.full(envs, np.inf)
    to_goal = np.zeros((envs, h * w))  # each env's distances to its episode's goal (a random goal changes)
    rows = np.arange(envs)

    def cells(xy):
        uv = xy_to_uv(xy, layout)
        return (np.clip(np.floor(uv[:, 1]).astype(int), 0, h - 1), np.clip(np.floor(uv[:, 0]).astype(int), 0, w - 1))

    while (finished < per_env).any():
        idx = np.flatnonzero(col.need_choice)
        if len(idx):
            col.set_choices(idx, learner.choose(idx, col.state, col.view))  # sampled, as in training
        active = finished < per_env
        r, c = cells(batch.state[:, :2])
        np.add.at(visits, (r[active], c[active]), 1)
        for i in np.flatnonzero(start_d < 0):  # the first step of an episode: its start and goal
            env = batch.envs[i].unwrapped
            to_goal[i] = env.distances_from(tuple(env.goal_rc))
            start_d[i] = to_goal[i, r[i] * w + c[i]]
        d = to_goal[rows, r * w + c]
        best_d = np.minimum(best_d, np.where(d >= 0, d, np.inf))
        n_before = len(col.stats.returns)
        tr = col.step()
        just_ended = col.stats.envs[n_before:]
        for j, i in enumerate(just_ended):  # only the episodes of environments still under their quota
            if active[i]:
                finished[i] += 1
                success = col.stats.successes[n_before + j]
                counted.append(success)
                progress.append(1.0 if success > 0 or start_d[i] <= 0 else 1.0 - best_d[i] / start_d[i])
            start_d[i], best_d[i] = -1.0, np.inf
        # skills that ended while the episode went on (an env whose episode just ended was reset,
        # so its batch.state is a new start): the state after the skill's last action
        ended_episode = np.isin(tr["env"], just_ended)
        keep = ~ended_episode & np.isin(tr["env"], np.flatnonzero(active))
        if keep.any():
            raw = batch.state[tr["env"][keep], :2]
            rr, cc = cells(raw)
            np.add.at(ends, (rr, cc), 1)
    succ = np.asarray(counted, float)
    batch.close()
    learner.envs.close()
    learner.eval_envs.close()
    return {"run": str(run), "method": cfg.method, "env": cfg.env, "episodes": int(finished.sum()),
            "success": float(np.nanmean(succ)) if len(succ) else float("nan"),
            "progress": float(np.mean(progress)) if progress else float("nan"), "episode_progress": progress,
            "layout": list(layout.rows),
            "start": list(base.fixed_start) if base.fixed_start else None,
            "goal": list(base.fixed_goal) if base.fixed_goal else None, "visits": visits, "terminations": ends}


def draw_behaviour(results: list[dict], path: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plots import save_figure

    n = len(results)
    fig, axes = plt.subplots(n, 2, figsize=(8, 4 * n), squeeze=False)
    for row, res in zip(axes, results):
        rows = res["layout"]
        grid = np.array([list(r) for r in rows])
        for ax, key, cmap in ((row[0], "visits", "viridis"), (row[1], "terminations", "magma")):
            val = np.log1p(res[key].astype(float))
            val[grid == "#"] = np.nan
            m = np.ma.masked_invalid(val)
            cm = plt.get_cmap(cmap).copy()
            cm.set_bad("0.55")
            ax.imshow(m, cmap=cm, interpolation="nearest")
            if res.get("start"):
                ax.plot(res["start"][1], res["start"][0], "o", color="tab:green", ms=8)
            if res.get("goal"):
                ax.plot(res["goal"][1], res["goal"][0], "*", color="tab:red", ms=12)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{res['method'].upper()} {key} (log count)\n{res['episodes']} episodes, "
                         f"success {res['success']:.2f}, progress {res['progress']:.2f}", fontsize=8)
    return save_figure(fig, path)


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("behaviour", help="visitation and termination heatmaps of trained maze agents (Fig. 5)",
                       description="Sample trajectories of each rl run's final policy on its maze and draw "
                                   "where the agent goes and where its skills end (the paper's Figure 5). "
                                   "Writes DIR/behaviour.png and DIR/behaviour.json (the counts per cell).")
    p.add_argument("runs", nargs="+", metavar="RUN", help="rl run folders (e.g. one SPiRL and one NBDI run)")
    p.add_argument("--episodes", type=int, default=100, help="episodes per run (default 100)")
    p.add_argument("--envs", type=int, default=10, help="environments in lock-step (default 10)")
    p.add_argument("--seed", type=int, default=12345)
    p.add_argument("--out", required=True, metavar="DIR")
    p.set_defaults(func=cmd_behaviour)


def cmd_behaviour(args: argparse.Namespace) -> int:
    from ..io import write_json_atomic
    from ..progress import progress_bar

    out = Path(args.out)
    results = []
    for run in progress_bar(args.runs, desc="behaviour", unit="run"):
        results.append(sample_behaviour(run, args.episodes, args.envs, args.seed))
    png = draw_behaviour(results, out / "behaviour.png")
    write_json_atomic(out / "behaviour.json", [
        {**{k: v for k, v in r.items() if k not in ("visits", "terminations")},
         "visits": r["visits"].astype(int).tolist(), "terminations": r["terminations"].astype(int).tolist()}
        for r in results])
    for r in results:
        print(f"{r['run']}: {r['method']}, {r['episodes']} episodes, success {r['success']:.2f}, progress "
              f"{r['progress']:.2f}, {int(r['terminations'].sum())} skill ends")
    print(f"wrote {png}", file=sys.stderr)
    return 0

