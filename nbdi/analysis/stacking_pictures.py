"""Block-stacking pictures: a rendered filmstrip of an expert episode and a montage of the agent's
views.

  nbdi stacking filmstrip --out film.png [--height 3] [--frames 8] [--seed 0]
  nbdi stacking views --out views.png [--height 3] [--frames 12] [--seed 0] [--no-mujoco]

Rendering is MuJoCo's offscreen renderer (``MUJOCO_GL=egl`` unless set; ``osmesa`` works too after
``apt-get install libosmesa6``). The views are the rasterised 32x32 frames the agent sees, beside
MuJoCo's rendering of the same states from a camera that follows the gripper.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from ..io import json_line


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


def add_commands(sub: argparse._SubParsersAction) -> None:
    from ..cli_args import add_group

    gsub = add_group(sub, "stacking", help="block-stacking pictures: expert filmstrip, view montage",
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
