"""Kitchen pictures: a rendered filmstrip of an expert episode, and the decision points on the
subtask timeline (the paper's Figure 1 idea: the state-action novelty should peak where one
subtask ends and several next ones are possible).

  nbdi kitchen filmstrip --out film.png [--tasks microwave kettle ...] [--frames 8]
  nbdi kitchen timeline --data DATA.h5 --labels LABELS.h5 --out timeline.png [--episodes 4]

Rendering is MuJoCo's offscreen renderer (``MUJOCO_GL=egl`` by default here; ``osmesa`` works
too after ``apt-get install libosmesa6``).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from ..io import json_line

if TYPE_CHECKING:
    from ..data.dataset import TrajectoryDataset
    from ..envs.kitchen import KitchenTaskEnv
    from ..novelty.io import SkillLabels


def record_expert(tasks: Sequence[str], *, seed: int = 0, max_steps: int = 500) -> tuple[list[np.ndarray], dict]:
    """Run the expert through ``tasks`` without rendering: (env, physics states per step,
    {step: subtasks that counted at it}). The env stays open for :func:`render_states`."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    from ..collect.kitchen_expert import KitchenExpert, Style
    from ..envs.kitchen import KitchenTaskEnv

    env = KitchenTaskEnv(tasks=tasks, render_mode="rgb_array", width=320, height=240,
                         max_episode_steps=max_steps)
    model, data = env.sim
    spec = mujoco.mjtState.mjSTATE_PHYSICS

    def state():
        buf = np.empty(mujoco.mj_stateSize(model, spec))
        mujoco.mj_getState(model, data, buf, spec)
        return buf

    obs, info = env.reset(seed=seed)
    expert = KitchenExpert(env, tasks, Style(), np.random.default_rng(seed))
    states, events, counted = [state()], {}, 0
    for t in range(1, max_steps + 1):
        a = expert.act(obs)
        if a is None:
            break
        obs, _, term, trunc, info = env.step(a)
        states.append(state())
        if len(info["completed_tasks"]) > counted:
            events[t] = info["completed_tasks"][counted:]
            counted = len(info["completed_tasks"])
        if term or trunc:
            break
    return env, states, events


def render_states(env: KitchenTaskEnv, states: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Frames of recorded physics states. The episode is over: writing the simulator's state to
    draw a picture changes nothing the expert did."""
    import mujoco

    model, data = env.sim
    frames = []
    for s in states:
        mujoco.mj_setState(model, data, s, mujoco.mjtState.mjSTATE_PHYSICS)
        mujoco.mj_forward(model, data)
        frames.append(env.render().copy())
    return frames


def filmstrip(out: str | Path, tasks: Sequence[str] = ("microwave", "kettle", "light switch", "slide cabinet"),
              *, frames: int = 8, seed: int = 0) -> dict:
    """A strip of ``frames`` rendered frames: the start, the step each subtask counted, and evenly
    spaced frames in between, captioned with the step and the subtasks done."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plots import save_figure

    env, states, events = record_expert(list(tasks), seed=seed)
    T = len(states) - 1
    picks = {0, T, *events}
    for t in np.linspace(0, T, frames).astype(int):
        if len(picks) >= frames:
            break
        picks.add(int(t))
    picks = sorted(picks)[:max(frames, len(events) + 2)]
    try:
        images = dict(zip(picks, render_states(env, [states[t] for t in picks])))
    finally:
        env.close()
    fig, axes = plt.subplots(1, len(picks), figsize=(2.4 * len(picks), 2.3))
    done: list[str] = []
    for ax, t in zip(np.atleast_1d(axes), picks):
        done = [x for s, names in events.items() if s <= t for x in names]
        ax.imshow(images[t])
        ax.set_axis_off()
        caption = f"step {t}" + (f"\n+ {', '.join(events[t])}" if t in events else f"\n{len(done)} done")
        ax.set_title(caption, fontsize=8, color="tab:green" if t in events else "black")
    fig.suptitle(f"scripted expert: {' -> '.join(tasks)} ({T} steps)", fontsize=10)
    save_figure(fig, out)
    return {"png": str(out), "steps": T, "events": {int(k): v for k, v in events.items()}, "frames": picks}


def completion_steps(completed: np.ndarray) -> dict[int, int]:
    """``{subtask index: step}`` where each subtask's completed flag turned on (T, 7) bool."""
    on = np.diff(np.vstack([np.zeros((1, completed.shape[1]), bool), completed]).astype(int), axis=0) > 0
    return {int(j): int(np.flatnonzero(on[:, j])[0]) for j in range(completed.shape[1]) if on[:, j].any()}


def decision_points_near_subtask_ends(ds: TrajectoryDataset, labels: SkillLabels,
                                      window: tuple[int, int] = (-10, 20)) -> dict:
    """Decision points around subtask ends: of the steps from ``window[0]`` to ``window[1]``
    around each completion (the last motion, letting go, backing out), the fraction that are
    decision points, against the fraction over all steps (``enrichment`` = their ratio); and the
    share of completions with at least one decision point in the window, against the share a
    uniform spread of as many decision points would give."""
    a, b = window
    in_window = steps = any_hits = n = 0
    dp_total = 0
    chance = []
    for e in range(ds.num_episodes):
        ep = ds.episode(e)
        lo, T = int(labels.starts[e]), int(labels.lengths[e])
        dp = np.asarray(labels.decision_point[lo:lo + T], bool)
        dp_total += int(dp.sum())
        for t in completion_steps(ep["completed_tasks"]).values():
            seg = dp[max(0, t + a):min(T, t + b + 1)]
            n += 1
            in_window += int(seg.sum())
            steps += len(seg)
            any_hits += bool(seg.any())
        chance.append(1.0 - (1.0 - dp.mean()) ** (b - a + 1) if T else 0.0)
    overall = dp_total / max(1, int(np.sum(labels.lengths[:ds.num_episodes])))
    window_rate = in_window / max(1, steps)
    return {"subtask_ends": n, "window": [a, b], "window_rate": window_rate, "overall_rate": overall,
            "enrichment": window_rate / overall if overall else float("nan"),
            "fraction": any_hits / max(1, n), "chance": float(np.mean(chance)) if chance else float("nan")}


def timeline(data: str | Path, labels_path: str | Path, out: str | Path, *, episodes: int = 4,
             seed: int = 0) -> dict:
    """Per episode: the novelty over time (threshold dashed), decision points (red ticks), and a
    coloured band per subtask from the previous completion to its own."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..data.formats import load_dataset
    from ..envs.kitchen import ALL_TASKS
    from ..novelty.io import read_labels
    from ..plots import save_figure

    ds = load_dataset(data)
    if "completed_tasks" not in ds:
        raise ValueError(f"{data}: no per-step 'completed_tasks' (a dataset from `nbdi collect kitchen`)")
    labels = read_labels(labels_path)
    if len(labels.lengths) != ds.num_episodes:
        raise ValueError(f"{labels_path} labels {len(labels.lengths)} episodes, {data} has {ds.num_episodes}")
    rng = np.random.default_rng(seed)
    chosen = sorted(rng.choice(ds.num_episodes, min(episodes, ds.num_episodes), replace=False).tolist())
    threshold = labels.summary.get("threshold")
    colours = dict(zip(ALL_TASKS, plt.cm.tab10.colors))
    fig, axes = plt.subplots(len(chosen), 1, figsize=(10, 1.9 * len(chosen)), squeeze=False)
    for ax, e in zip(axes[:, 0], chosen):
        ep = ds.episode(e)
        lo, T = int(labels.starts[e]), int(labels.lengths[e])
        nov, dp = labels.novelty[lo:lo + T], labels.decision_point[lo:lo + T]
        ends = sorted((t, ALL_TASKS[j]) for j, t in completion_steps(ep["completed_tasks"]).items())
        prev = 0
        for t, name in ends:
            ax.axvspan(prev, t, color=colours[name], alpha=0.18, lw=0)
            ax.text((prev + t) / 2, 1.02, name, transform=ax.get_xaxis_transform(), ha="center", fontsize=7)
            ax.axvline(t, color=colours[name], lw=1.2)
            prev = t
        ax.plot(np.arange(T), nov, color="black", lw=0.8)
        if threshold is not None:
            ax.axhline(threshold, color="gray", ls="--", lw=0.8)
        ymax = np.nanmax(nov) if np.isfinite(nov).any() else 1.0
        ax.plot(np.flatnonzero(dp), np.full(int(dp.sum()), ymax * 1.05), "v", color="tab:red", ms=4)
        ax.set_xlim(0, T)
        ax.set_ylabel(f"ep {e}\nnovelty", fontsize=8)
    axes[-1, 0].set_xlabel("step")
    stats = decision_points_near_subtask_ends(ds, labels)
    a, b = stats["window"]
    fig.suptitle(f"decision points (red) on the subtask timeline (vertical lines: subtask completions); from {a} to "
                 f"+{b} steps around a completion {stats['window_rate']:.1%} of steps are decision points, "
                 f"{stats['enrichment']:.1f}x the {stats['overall_rate']:.1%} overall", fontsize=9)
    fig.tight_layout()
    save_figure(fig, out)
    return {"png": str(out), "episodes": chosen, **stats}


def add_commands(sub: argparse._SubParsersAction) -> None:
    from ..cli_args import add_group

    gsub = add_group(sub, "kitchen", help="Franka kitchen pictures: expert filmstrip, decision-point timeline",
                     description="Pictures of the Franka kitchen data: a rendered filmstrip of the scripted "
                                 "expert, and NBDI's decision points on the subtask timeline.")
    p = gsub.add_parser("filmstrip", help="render an expert episode as a strip of frames",
                        description="Run the scripted expert through TASKS with MuJoCo's offscreen renderer "
                                    "(MUJOCO_GL=egl unless set) and save a strip of frames: the start, the "
                                    "step each subtask counted, and evenly spaced frames in between.")
    p.add_argument("--out", required=True, metavar="PNG")
    p.add_argument("--tasks", nargs="+", default=["microwave", "kettle", "light switch", "slide cabinet"],
                   help="subtasks in order (default: microwave kettle 'light switch' 'slide cabinet')")
    p.add_argument("--frames", type=int, default=8)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_filmstrip)
    p = gsub.add_parser("timeline", help="decision points on the subtask timeline of a few episodes",
                        description="For a few episodes of a kitchen dataset (from `nbdi collect kitchen`), "
                                    "plot the state-action novelty with its threshold, the decision points "
                                    "and the subtask segments, and report how concentrated the decision "
                                    "points are from 10 steps before to 20 after a subtask's completion "
                                    "(the last motion, letting go, backing out) against all steps.")
    p.add_argument("--data", required=True, metavar="DATA")
    p.add_argument("--labels", required=True, metavar="LABELS", help="labels.h5 from `nbdi novelty label`")
    p.add_argument("--out", required=True, metavar="PNG")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_timeline)


def cmd_filmstrip(args: argparse.Namespace) -> int:
    from ..envs.kitchen import ALL_TASKS

    bad = [t for t in args.tasks if t not in ALL_TASKS]
    if bad:
        raise ValueError(f"unknown kitchen subtask(s) {bad}; known: {list(ALL_TASKS)}")
    r = filmstrip(args.out, args.tasks, frames=args.frames, seed=args.seed)
    print(f"wrote {r['png']}: {r['steps']} steps, subtasks counted at {r['events']}")
    return 0


def cmd_timeline(args: argparse.Namespace) -> int:
    r = timeline(args.data, args.labels, args.out, episodes=args.episodes, seed=args.seed)
    if args.json:
        print(json_line(r))
    else:
        a, b = r["window"]
        print(f"wrote {r['png']}: episodes {r['episodes']}; {r['subtask_ends']} subtask ends: from {a} to +{b} steps "
              f"around them {r['window_rate']:.3f} of steps are decision points ({r['enrichment']:.2f}x the overall "
              f"{r['overall_rate']:.3f}); {r['fraction']:.2f} of the ends have one (uniform spread: {r['chance']:.2f})")
    return 0

