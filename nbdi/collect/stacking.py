"""``nbdi collect stacking``: block-stacking demonstrations, task-agnostic.

Each episode starts a random 5-block scene (``nbdi/StackingData-v0``: blocks at random positions,
random gripper start) and the scripted expert (:mod:`nbdi.collect.stacking_expert`) builds one
tower of a random height (2-4 blocks) from blocks in a random order, on a random block. No
episode builds the downstream layout (11 blocks in a row, one tall tower). Per step: the
gripper's 5-d state (``observations``), the 32x32 view (``images``, one frame: stack two for the
observation), the blocks' poses (``blocks``, (5, 3): y, z, angle), the action, the stack height
(``rewards``) and the expert's phase (``phases``, an index into ``PHASES``). Per episode: the
tower (``order``), its height, the style, the seed and ``success`` (the tower stands at the end).
Chunks of episodes run in worker processes; the dataset does not depend on their number.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..config import require, require_ranges

# Local imports: the environment, its expert and the writer are imported inside the functions that
# collect. The pipeline and the command line read this module's StackingCollectConfig (its defaults
# and checks) to plan and validate a collect stage, and must not pay for importing the stacking env
# (MuJoCo) to do so.

if TYPE_CHECKING:
    from ..envs.stacking import StackingEnv
    from .stacking_expert import Style

PHASES = ("rise", "approach", "descend", "close", "lift", "carry", "lower", "release", "done")


@dataclass
class StackingCollectConfig:
    episodes: int = 1000
    n_blocks: int = 5
    min_height: int = 2  # blocks in the tower, uniform in [min_height, max_height]
    max_height: int = 4
    max_episode_steps: int = 600  # towers of 4 take ~300 steps
    hold_steps: int = 5  # open-handed steps after the expert is done, ending the episode
    speed: tuple[float, float] = (0.5, 1.0)  # the expert's top speed, a fraction of the action range
    jitter: tuple[float, float] = (0.0, 0.01)  # m, the placement's offset on the tower
    grip_steps: tuple[int, int] = (4, 8)  # steps spent closing / opening the fingers
    action_noise: float = 0.0  # std of Gaussian noise on the executed dy, dz (the data keeps the expert's)
    seed: int = 0
    workers: int = 1
    chunk: int = 25  # episodes per worker task

    def __post_init__(self) -> None:
        require_ranges(self, at_least_one=("episodes", "n_blocks", "min_height", "max_height", "max_episode_steps",
                                           "workers", "chunk"), at_least_zero=("hold_steps",))
        require(self.min_height <= self.max_height <= self.n_blocks, "max_height",
                f"min_height <= max_height <= n_blocks ({self.n_blocks})", self.max_height)
        require(0 < self.speed[0] <= self.speed[1] <= 1, "speed", "a range [low, high] in (0, 1]", list(self.speed))
        require(self.action_noise >= 0, "action_noise", "a number >= 0", self.action_noise)


def run_episode(env: StackingEnv, order: list[int], style: Style, rng: np.random.Generator, *, seed: int,
                max_steps: int, hold_steps: int = 5, action_noise: float = 0.0) -> tuple[dict, dict, dict]:
    """One demonstration on ``env`` (already built): ``(steps, metadata, final)``."""
    from .stacking_expert import StackingExpert

    obs, info = env.reset(seed=seed)
    expert = StackingExpert(env, order, style, rng)
    rec: dict[str, list] = {k: [] for k in ("observations", "images", "blocks", "actions", "rewards", "phases")}
    held = 0
    truncated = False
    while held < hold_steps:
        action = expert.act()
        executed = action.copy()
        if action_noise > 0:
            executed[:2] = np.clip(executed[:2] + rng.normal(0, action_noise, 2), -1, 1)
        rec["observations"].append(obs["state"])
        rec["images"].append(obs["view"][..., -3:])
        rec["blocks"].append(obs["blocks"])
        rec["actions"].append(action.astype(np.float32))
        rec["phases"].append(PHASES.index("done" if expert.done else expert.phase))
        obs, reward, _, _, info = env.step(executed)
        rec["rewards"].append(reward)
        held += expert.done
        if len(rec["actions"]) >= max_steps:
            truncated = not expert.done or held < hold_steps
            break
    t = len(rec["actions"])
    height = len(order)
    success = (not expert.failed) and info["stack_height"] == height - 1 and not truncated
    steps = {"observations": np.asarray(rec["observations"], np.float32),
             "images": np.asarray(rec["images"], np.uint8),
             "blocks": np.asarray(rec["blocks"], np.float32),
             "actions": np.asarray(rec["actions"], np.float32),
             "rewards": np.asarray(rec["rewards"], np.float32),
             "phases": np.asarray(rec["phases"], np.int8),
             "terminals": np.arange(t) == t - 1 if not truncated else np.zeros(t, bool),
             "truncations": np.zeros(t, bool) if not truncated else np.arange(t) == t - 1}
    meta = {"order": [int(i) for i in order], "height": height, "final_stack_height": int(info["stack_height"]),
            "success": bool(success), "length": t, "style": asdict(style), "seed": int(seed)}
    final = {"observations": obs["state"].astype(np.float32), "images": obs["view"][..., -3:],
             "blocks": obs["blocks"].astype(np.float32)}
    return steps, meta, final


def _collect_chunk(args) -> list[tuple[dict, dict, dict]]:
    from ..envs.stacking import StackingEnv
    from ..seeding import derive_seed
    from .stacking_expert import Style

    cfg_dict, start, n = args
    cfg = StackingCollectConfig(**cfg_dict)
    env = StackingEnv(n_blocks=cfg.n_blocks, max_episode_steps=cfg.max_episode_steps + cfg.hold_steps)
    out = []
    for i in range(start, start + n):
        rng = np.random.default_rng(derive_seed(cfg.seed, "stacking-episode", i))
        height = int(rng.integers(cfg.min_height, cfg.max_height + 1))
        order = [int(b) for b in rng.permutation(cfg.n_blocks)[:height]]
        style = Style(speed=float(rng.uniform(*cfg.speed)), jitter=float(rng.uniform(*cfg.jitter)),
                      grip_steps=int(rng.integers(cfg.grip_steps[0], cfg.grip_steps[1] + 1)))
        out.append(run_episode(env, order, style, rng, seed=derive_seed(cfg.seed, "stacking-reset", i),
                               max_steps=cfg.max_episode_steps, hold_steps=cfg.hold_steps,
                               action_noise=cfg.action_noise))
    env.close()
    return out


def collect_stacking(cfg: StackingCollectConfig, path: str | os.PathLike, *, progress: bool = True,
                     run_dir: str | os.PathLike | None = None, overwrite: bool = False) -> dict:
    from ..data.native import NativeWriter
    from ..envs.stacking import VIEW_SPAN
    from ..progress import progress_bar
    from ..runs import Run
    from . import finish_collection, ordered_map, write_chunks

    chunks = [(asdict(cfg), s, min(cfg.chunk, cfg.episodes - s)) for s in range(0, cfg.episodes, cfg.chunk)]
    path = Path(path)
    run_dir = Path(run_dir) if run_dir is not None else path.with_suffix(".collect")
    attrs = {"env": "nbdi/StackingData-v0", "generator": "nbdi collect stacking", "config": asdict(cfg),
             "state": "gripper y, z, vy, vz, finger opening (m, m/s)",
             "images": f"32x32 view of a {VIEW_SPAN} m window centred on the gripper; stack 2 consecutive frames "
                       "for the observation",
             "blocks": "per block: y, z (m), angle about x (rad)", "phases": list(PHASES)}
    t0 = time.perf_counter()
    per_height: dict[int, list[int]] = {h: [0, 0] for h in range(cfg.min_height, cfg.max_height + 1)}

    def row(i: int, meta: dict) -> dict:
        per_height[meta["height"]][0] += meta["success"]
        per_height[meta["height"]][1] += 1
        return {"episode": i, "height": meta["height"], "final_stack_height": meta["final_stack_height"],
                "success": int(meta["success"]), "length": meta["length"]}

    with Run(run_dir, cfg, overwrite=overwrite, resume=False) as run:
        run.log(f"collecting {cfg.episodes} stacking episodes with {cfg.workers} worker(s) -> {path}")
        with ordered_map(_collect_chunk, chunks, cfg.workers) as results, NativeWriter(path, attrs=attrs) as writer:
            bar = progress_bar(total=cfg.episodes, desc="collecting stacking", unit="ep", disable=not progress)
            lengths, n_success = write_chunks(results, writer, run, bar, row)
        seconds = time.perf_counter() - t0
        heights = {str(h): (c / n if n else None) for h, (c, n) in per_height.items()}
        return finish_collection(run, path, run_dir, lengths, n_success, seconds,
                                 {"success_by_height": heights, "episodes_by_height":
                                  {str(h): n for h, (_, n) in per_height.items()}})
