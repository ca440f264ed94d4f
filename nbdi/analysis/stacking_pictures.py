"""Block-stacking pictures: a rendered filmstrip of an expert episode and a montage of the agent's
views.

  nbdi stacking filmstrip --out film.png [--height 3] [--frames 8] [--seed 0]
  nbdi stacking views --out views.png [--height 3] [--frames 12] [--seed 0] [--no-mujoco]
  nbdi stacking decisions --data DATA.h5 --labels LABELS.h5 --out decisions.png

Rendering is MuJoCo's offscreen renderer (``MUJOCO_GL=egl`` unless set; ``osmesa`` works too after
``apt-get install libosmesa6``). The views are the rasterised 32x32 frames the agent sees, beside
MuJoCo's rendering of the same states from a camera that follows the gripper.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..io import json_line

if TYPE_CHECKING:
    from ..data.dataset import TrajectoryDataset
    from ..novelty.io import SkillLabels


def record_expert(height: int = 3, *, seed: int = 0, max_steps: int = 600) -> tuple:
    """Run the expert on a random 5-block scene, building a tower of ``height`` blocks: (env, the
    physics (qpos, qvel) per step, the expert's phase per step, the stack height per step). The env
    stays open for rendering."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from ..collect.stacking_expert import StackingExpert, Style
    from ..envs.stacking import StackingEnv

    env = StackingEnv(render_mode="rgb_array", render_size=320, max_episode_steps=max_steps)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    order = [int(b) for b in rng.permutation(env.n_blocks)[:height]]
    expert = StackingExpert(env, order, Style(), rng)
    states = [(env.data.qpos.copy(), env.data.qvel.copy())]
    phases, heights = [expert.phase], [0]
    while not expert.done and len(states) <= max_steps:
        _, _, _, _, info = env.step(expert.act())
        states.append((env.data.qpos.copy(), env.data.qvel.copy()))
        phases.append("done" if expert.done else expert.phase)
        heights.append(info["stack_height"])
    return env, states, phases, heights


def _set_state(env, state) -> None:
    import mujoco

    env.data.qpos[:], env.data.qvel[:] = state
    mujoco.mj_forward(env.model, env.data)


def _events(phases: list[str]) -> dict[int, str]:
    """Steps where a grasp closes and a release opens: the moments the paper reads as decision points."""
    out = {}
    for t in range(1, len(phases)):
        if phases[t] != phases[t - 1] and phases[t] in ("close", "release"):
            out[t] = "grasp" if phases[t] == "close" else "release"
    return out


def filmstrip(out: str | Path, *, height: int = 3, frames: int = 8, seed: int = 0) -> dict:
    """A strip of rendered frames: the start, every grasp and release, evenly spaced frames between,
    captioned with the step, the expert's phase and the stack height."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plots import save_figure

    env, states, phases, heights = record_expert(height, seed=seed)
    T = len(states) - 1
    events = _events(phases)
    picks = {0, T, *events}
    for t in np.linspace(0, T, frames).astype(int):
        if len(picks) >= max(frames, len(events) + 2):
            break
        picks.add(int(t))
    picks = sorted(picks)
    try:
        images = {}
        for t in picks:
            _set_state(env, states[t])
            images[t] = env.render()
    finally:
        env.close()
    cols = min(len(picks), 8)
    rows = -(-len(picks) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.2 * cols, 2.3 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for ax, t in zip(axes.ravel(), picks):
        ax.imshow(images[t])
        caption = f"step {t}: {events.get(t, phases[t])}\nstack {heights[t]}"
        ax.set_title(caption, fontsize=8, color="tab:green" if t in events else "black")
    fig.suptitle(f"scripted expert: a tower of {height} blocks ({T} steps; green: grasps and releases)",
                 fontsize=10)
    save_figure(fig, out)
    return {"png": str(out), "steps": T, "final_stack_height": heights[-1],
            "events": {int(k): v for k, v in events.items()}, "frames": picks}


def view_montage(out: str | Path, *, height: int = 3, frames: int = 12, seed: int = 0, mujoco: bool = True) -> dict:
    """The agent's 32x32 rasterised views at evenly spaced steps of an expert episode; with
    ``mujoco``, MuJoCo's rendering of the same states below them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..envs.stacking import rasterise_views
    from ..plots import save_figure

    env, states, phases, _ = record_expert(height, seed=seed)
    picks = np.linspace(0, len(states) - 1, frames).astype(int).tolist()
    raster, rendered = [], []
    try:
        for t in picks:
            _set_state(env, states[t])
            raster.append(rasterise_views(env.gripper_joints[None], env.block_poses[None], env.table_half)[0])
            if mujoco:
                rendered.append(env._render_camera(32, follow=True))
    finally:
        env.close()
    rows = 2 if mujoco else 1
    fig, axes = plt.subplots(rows, len(picks), figsize=(1.3 * len(picks), 1.5 * rows), squeeze=False)
    for i, t in enumerate(picks):
        axes[0, i].imshow(raster[i], interpolation="nearest")
        axes[0, i].set_title(f"{t}: {phases[t]}", fontsize=7)
        if mujoco:
            axes[1, i].imshow(rendered[i], interpolation="nearest")
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    axes[0, 0].set_ylabel("raster", fontsize=8)
    if mujoco:
        axes[1, 0].set_ylabel("MuJoCo", fontsize=8)
    fig.suptitle("the agent's views (32x32, 0.48 m across, centred on the gripper)", fontsize=9)
    save_figure(fig, out)
    return {"png": str(out), "frames": picks, "mujoco": mujoco}


def decisions_by_phase(ds: TrajectoryDataset, labels: SkillLabels, window: int = 3) -> dict:
    """Where the decision points fall in stacking data (``phases`` from ``nbdi collect stacking``):
    the share of each expert phase's steps that are decision points, and the share of the steps
    within ``window`` of a grasp (the fingers start closing) or a release (they start opening),
    each against the share over all steps (``enrichment``)."""
    from ..collect.stacking import PHASES

    if "phases" not in ds:
        raise ValueError("the dataset has no per-step 'phases' (a dataset from `nbdi collect stacking`)")
    labels.check_matches(ds)
    phases = np.asarray(ds["phases"][:], int)
    dp = np.asarray(labels.decision_point, bool)
    overall = float(dp.mean())
    per_phase = {name: (float(dp[phases == i].mean()) if (phases == i).any() else None)
                 for i, name in enumerate(PHASES)}
    moments = {}
    for name in ("close", "release"):
        near = np.zeros(len(phases), bool)
        for e in range(ds.num_episodes):
            lo, T = int(ds.starts[e]), int(ds.lengths[e])
            ph = phases[lo:lo + T]
            for t in np.flatnonzero((ph == PHASES.index(name)) & (np.r_[-1, ph[:-1]] != PHASES.index(name))):
                near[lo + max(0, t - window):lo + min(T, t + window + 1)] = True
        rate = float(dp[near].mean()) if near.any() else float("nan")
        moments["grasp" if name == "close" else "release"] = {
            "rate": rate, "enrichment": rate / overall if overall else float("nan"),
            "share_of_decision_points": float(dp[near].sum() / max(1, dp.sum()))}
    return {"overall_rate": overall, "window": window, "by_phase": per_phase, "moments": moments}


def decisions_picture(data: str | Path, labels_path: str | Path, out: str | Path, *, frames: int = 12) -> dict:
    """The decision points' share per expert phase (bars, the overall share dashed) and the
    ``frames`` most novel transitions' views, captioned with their phase."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..collect.stacking import PHASES
    from ..data.formats import load_dataset
    from ..novelty.io import read_labels
    from ..plots import save_figure

    ds = load_dataset(data)
    labels = read_labels(labels_path)
    stats = decisions_by_phase(ds, labels)
    top = np.argsort(-np.nan_to_num(np.asarray(labels.novelty, float), nan=-np.inf))[:frames]
    phases = np.asarray(ds["phases"][:], int)
    fig = plt.figure(figsize=(1.3 * frames, 4.6))
    grid = fig.add_gridspec(2, frames, height_ratios=[2.2, 1])
    bars = fig.add_subplot(grid[0, :])
    names = [n for n in PHASES if stats["by_phase"][n] is not None]
    bars.bar(names, [stats["by_phase"][n] for n in names], color="tab:blue")
    bars.axhline(stats["overall_rate"], color="0.3", ls="--", lw=1, label=f"all steps {stats['overall_rate']:.1%}")
    bars.set_ylabel("decision points / steps")
    m = stats["moments"]
    bars.set_title(f"decision points per expert phase; within {stats['window']} steps of a grasp "
                   f"{m['grasp']['rate']:.1%} ({m['grasp']['enrichment']:.1f}x), of a release "
                   f"{m['release']['rate']:.1%} ({m['release']['enrichment']:.1f}x)", fontsize=9)
    bars.legend(fontsize=8)
    images = ds["images"]
    for j, row in enumerate(sorted(top.tolist())):
        ax = fig.add_subplot(grid[1, j])
        ax.imshow(images[row], interpolation="nearest")
        ax.set_title(PHASES[phases[row]], fontsize=7)
        ax.set_axis_off()
    fig.suptitle("where the novelty module puts decision points in the stacking data (bottom: the most novel "
                 "transitions' views)", fontsize=9)
    save_figure(fig, out)
    return {"png": str(out), **stats}


def add_commands(sub: argparse._SubParsersAction) -> None:
    from ..cli_args import add_group

    gsub = add_group(sub, "stacking", help="block-stacking pictures: expert filmstrip, view montage, decision points",
                     description="Pictures of the block-stacking environment: a rendered filmstrip of the "
                                 "scripted expert, and the agent's views.")
    p = gsub.add_parser("filmstrip", help="render an expert episode as a strip of frames",
                        description="Run the scripted expert on a random 5-block scene (nbdi/StackingData-v0) "
                                    "building one tower, render it with MuJoCo's offscreen renderer "
                                    "(MUJOCO_GL=egl unless set) and save the frames of the start, every grasp "
                                    "and release, and evenly spaced steps between.")
    p.add_argument("--out", required=True, metavar="PNG")
    p.add_argument("--height", type=int, default=3, choices=[2, 3, 4, 5], help="blocks in the tower (default 3)")
    p.add_argument("--frames", type=int, default=8)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_filmstrip)
    p = gsub.add_parser("views", help="a montage of the agent's 32x32 views along an expert episode",
                        description="The rasterised 32x32 views the agent sees at evenly spaced steps of an "
                                    "expert episode, above MuJoCo's rendering of the same states from a camera "
                                    "that follows the gripper (--no-mujoco: the raster row only).")
    p.add_argument("--out", required=True, metavar="PNG")
    p.add_argument("--height", type=int, default=3, choices=[2, 3, 4, 5])
    p.add_argument("--frames", type=int, default=12)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-mujoco", dest="mujoco", action="store_false", help="skip MuJoCo's rendering")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_views)
    p = gsub.add_parser("decisions", help="where the decision points fall: per expert phase, and the most novel views",
                        description="For a stacking dataset (from `nbdi collect stacking`) and its labels (from "
                                    "`nbdi novelty label`): the share of each expert phase's steps that are "
                                    "decision points, the share near grasps and releases against all steps "
                                    "(the paper reads the decision points as grasp / release moments), and the "
                                    "views of the most novel transitions.")
    p.add_argument("--data", required=True, metavar="DATA")
    p.add_argument("--labels", required=True, metavar="LABELS", help="labels.h5 from `nbdi novelty label`")
    p.add_argument("--out", required=True, metavar="PNG")
    p.add_argument("--frames", type=int, default=12)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_decisions)


def cmd_filmstrip(args: argparse.Namespace) -> int:
    r = filmstrip(args.out, height=args.height, frames=args.frames, seed=args.seed)
    print(json_line(r) if args.json else
          f"wrote {r['png']}: {r['steps']} steps, final stack height {r['final_stack_height']}, "
          f"grasps and releases at {r['events']}")
    return 0


def cmd_views(args: argparse.Namespace) -> int:
    r = view_montage(args.out, height=args.height, frames=args.frames, seed=args.seed, mujoco=args.mujoco)
    print(json_line(r) if args.json else f"wrote {r['png']}: views at steps {r['frames']}")
    return 0


def cmd_decisions(args: argparse.Namespace) -> int:
    r = decisions_picture(args.data, args.labels, args.out, frames=args.frames)
    if args.json:
        print(json_line(r))
    else:
        m = r["moments"]
        print(f"wrote {r['png']}: {r['overall_rate']:.1%} of steps are decision points; within {r['window']} steps "
              f"of a grasp {m['grasp']['rate']:.1%} ({m['grasp']['enrichment']:.1f}x), of a release "
              f"{m['release']['rate']:.1%} ({m['release']['enrichment']:.1f}x)")
    return 0
