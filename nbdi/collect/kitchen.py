"""``nbdi collect kitchen``: task-agnostic Franka kitchen demonstrations from the scripted expert.

Each episode runs the expert (:mod:`nbdi.collect.kitchen_expert`) through 3 or 4 subtasks in a
random order, in the style of D4RL's "mixed" data: the downstream sequence (microwave, kettle,
bottom burner, light switch, in that order) is never demonstrated. Orders where the hinge door,
once open, blocks the slide cabinet's handle (slide after hinge) are not drawn. Variety comes
from the expert: speed, waypoint jitter and random warm-up motions (the env itself starts every
episode in the same state with tiny observation noise), and optionally from the posture it
starts from (``start_posture``).

Noise injection (DART, Laskey et al. 2017; off by default, ``action_noise``): while the fingers
are open (reaching, moving between subtasks) the env executes the expert's arm action plus
temporally correlated Gaussian noise (a per-episode std drawn from ``action_noise``), and the
dataset records the action the expert chose, so the demonstrations show the expert recovering
from states its clean runs never visit (the paper's teleoperated data have such recoveries; a
prior learned from clean scripted runs drifts off them in closed loop). Measured on 200
episodes, it did not make the priors drive the arm better (docs/skills.md), so the default is
the clean expert.

Per step the dataset holds ``observations`` (the paper's 30-d state), ``observations59`` (the
full FrankaKitchen observation), ``actions`` (the expert's), ``executed_actions`` (what the env
ran), ``rewards`` (+1 per subtask of the episode's own list completed in its order),
``terminals``/``truncations``, ``tasks_done`` (per subtask in ``ALL_TASKS`` order, whether its
elements are at the goal after the step) and ``completed_tasks`` (whether it has counted, in the
episode's order, by then). Metadata per episode: the task list, the style, the noise's std,
success, length. Episodes run in chunks (``chunk``) in parallel processes and are written in
order; every episode draws from its own seed and the expert's home postures are the same for all
(solved once on a canonical scene and shipped), so the dataset does not depend on the number of
workers (tested).
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Optional, Sequence

import numpy as np

from ..config import require, require_ranges

# Local imports: the environment, its expert and the writer are imported inside the functions that
# collect. The pipeline and the command line read this module's KitchenCollectConfig (its defaults and
# checks) to plan and validate a collect stage, and must not pay for importing the kitchen (MuJoCo,
# gymnasium-robotics) to do so.

if TYPE_CHECKING:
    from ..envs.kitchen import KitchenTaskEnv
    from .kitchen_expert import Style


@dataclass
class KitchenCollectConfig:
    episodes: int = 600
    min_tasks: int = 3
    max_tasks: int = 4
    max_episode_steps: int = 500  # the expert's chains of 4 take ~370 steps (median)
    speed: tuple[float, float] = (0.8, 1.2)  # the expert's step caps, scaled (uniform range)
    jitter: tuple[float, float] = (0.0, 0.015)  # m, offsets of the approach waypoints
    warmup_steps: tuple[int, int] = (0, 10)  # random smooth motions before the first subtask
    # rad, std per arm joint of a posture moved to before the first subtask (0: none)
    start_posture: float = 0.0
    # std of the noise added to the executed arm actions while the fingers are open (uniform range
    # per episode; 0: the clean expert, the default), and its AR(1) step correlation: the noise
    # drifts the arm rather than shaking it. Noise during grasps and pushes makes the scripts slip
    # (success 4/10 episodes at std 0.1, against 9/10 with the noise in free space only). With
    # [0, 0.15] and start_posture 0.15 the priors did not drive the arm better (docs/skills.md)
    action_noise: tuple[float, float] = (0.0, 0.0)
    noise_correlation: float = 0.8
    seed: int = 0
    workers: int = 1
    chunk: int = 10  # episodes per worker task

    def __post_init__(self) -> None:
        require_ranges(self, at_least_one=("episodes", "min_tasks", "max_tasks", "max_episode_steps", "workers",
                                           "chunk"), fraction=("noise_correlation",))
        require(self.start_posture >= 0, "start_posture", "a number >= 0", self.start_posture)
        require(0.0 <= self.action_noise[0] <= self.action_noise[1] <= 1.0, "action_noise",
                "a range [low, high] with 0 <= low <= high <= 1", list(self.action_noise))


def valid_order(tasks: Sequence[str]) -> bool:
    """Orders the dataset draws: not the downstream sequence itself, and not the slide cabinet
    after the hinge cabinet (the open door stands in front of the slide's handle)."""
    from ..envs.kitchen import DOWNSTREAM_TASKS

    tasks = list(tasks)
    if tasks == list(DOWNSTREAM_TASKS):
        return False
    if "hinge cabinet" in tasks and "slide cabinet" in tasks:
        return tasks.index("slide cabinet") < tasks.index("hinge cabinet")
    return True


def sample_tasks(rng: np.random.Generator, min_tasks: int = 3, max_tasks: int = 4) -> list[str]:
    from ..envs.kitchen import ALL_TASKS

    while True:
        n = int(rng.integers(min_tasks, max_tasks + 1))
        tasks = [str(t) for t in rng.choice(ALL_TASKS, n, replace=False)]
        if valid_order(tasks):
            return tasks


class ArmNoise:
    """AR(1) Gaussian noise on the 7 arm joints' actions, stationary std ``std``, added only while
    the fingers are open (closed: a grasp or a push, where a slip ends the subtask)."""

    def __init__(self, std: float, correlation: float, rng: np.random.Generator):
        self.std, self.rho, self.rng = float(std), float(correlation), rng
        self.eps = rng.normal(0.0, self.std, 7)

    def __call__(self, action: np.ndarray) -> np.ndarray:
        if self.std == 0.0:
            return action
        executed = np.array(action, copy=True)
        if action[7] > 0.0:
            executed[:7] = np.clip(executed[:7] + self.eps, -1.0, 1.0)
        self.eps = self.rho * self.eps + np.sqrt(1.0 - self.rho ** 2) * self.rng.normal(0.0, self.std, 7)
        return executed


def run_episode(env: KitchenTaskEnv, tasks: Sequence[str], style: Style, rng: np.random.Generator, *,
                seed: Optional[int] = None, max_steps: int = 500,
                noise: Optional[ArmNoise] = None) -> tuple[dict, dict, dict]:
    """One expert episode on ``env`` (a :class:`~nbdi.envs.kitchen.KitchenTaskEnv` whose task list
    is ``tasks``): ``(steps, metadata, final)``. It ends when the expert's script does (or at
    ``max_steps``); success = every subtask counted in order and still done at the end. With
    ``noise`` the env executes ``noise(action)``; ``actions`` holds the expert's own."""
    from ..envs.kitchen import ALL_TASKS
    from .kitchen_expert import KitchenExpert

    if list(env.tasks) != list(tasks):
        raise ValueError(f"the env's tasks {list(env.tasks)} differ from the episode's {list(tasks)}")
    obs, info = env.reset(seed=seed)
    expert = KitchenExpert(env, tasks, style, rng)
    states, full = [obs], [info["observation59"]]
    actions, executed, rewards, terms, truncs, done, counted = [], [], [], [], [], [], []
    term = False
    for _ in range(max_steps):
        a = expert.act(obs)
        if a is None:
            break
        a_exec = noise(a) if noise is not None else a
        obs, r, term, trunc, info = env.step(a_exec)
        actions.append(a.astype(np.float32))
        executed.append(np.clip(a_exec, -1.0, 1.0).astype(np.float32))
        rewards.append(r)
        terms.append(term)
        truncs.append(bool(trunc and not term))
        done.append([t in info["tasks_done"] for t in ALL_TASKS])
        counted.append([t in info["completed_tasks"] for t in ALL_TASKS])
        states.append(obs)
        full.append(info["observation59"])
        if term or trunc:  # the last subtask counted (the env terminates), or the env's time limit
            break
    if actions and not term:
        truncs[-1] = True  # the script ran out of steps (or ended) before the last subtask counted
    success = bool(term) and all(t in info["tasks_done"] for t in tasks)
    steps = {"observations": np.asarray(states[:-1], np.float32), "observations59": np.asarray(full[:-1], np.float32),
             "actions": np.asarray(actions, np.float32), "executed_actions": np.asarray(executed, np.float32),
             "rewards": np.asarray(rewards, np.float32),
             "terminals": np.asarray(terms, bool), "truncations": np.asarray(truncs, bool),
             "tasks_done": np.asarray(done, bool).reshape(-1, len(ALL_TASKS)),
             "completed_tasks": np.asarray(counted, bool).reshape(-1, len(ALL_TASKS))}
    meta = {"tasks": list(tasks), "completed": list(info["completed_tasks"]), "success": success,
            "length": len(actions), "style": asdict(style), "seed": seed,
            "action_noise": noise.std if noise is not None else 0.0}
    final = {"observations": np.asarray(states[-1], np.float32), "observations59": np.asarray(full[-1], np.float32)}
    return steps, meta, final


def _collect_chunk(args) -> list[tuple[dict, dict, dict]]:
    cfg_dict, start, n = args
    cfg = KitchenCollectConfig(**cfg_dict)
    from ..envs.kitchen import KitchenTaskEnv
    from ..seeding import derive_seed
    from .kitchen_expert import Style

    out = []
    envs: dict[tuple, KitchenTaskEnv] = {}
    for i in range(start, start + n):
        rng = np.random.default_rng(derive_seed(cfg.seed, "kitchen-episode", i))
        tasks = sample_tasks(rng, cfg.min_tasks, cfg.max_tasks)
        style = Style(speed=float(rng.uniform(*cfg.speed)), jitter=float(rng.uniform(*cfg.jitter)),
                      warmup_steps=int(rng.integers(cfg.warmup_steps[0], cfg.warmup_steps[1] + 1)),
                      start_posture=cfg.start_posture)
        # the noise has a stream of its own, so that it leaves the expert's own draws alone
        noise_rng = np.random.default_rng(derive_seed(cfg.seed, "kitchen-noise", i))
        noise = ArmNoise(float(noise_rng.uniform(*cfg.action_noise)), cfg.noise_correlation, noise_rng)
        key = tuple(tasks)
        if key not in envs:
            envs[key] = KitchenTaskEnv(tasks=tasks, max_episode_steps=cfg.max_episode_steps)
        out.append(run_episode(envs[key], tasks, style, rng, seed=derive_seed(cfg.seed, "kitchen-reset", i),
                               max_steps=cfg.max_episode_steps, noise=noise))
    for env in envs.values():
        env.close()
    return out


def collect_kitchen(cfg: KitchenCollectConfig, path: str | os.PathLike, *, progress: bool = True,
                    run_dir: str | os.PathLike | None = None, overwrite: bool = False) -> dict:
    from ..data.native import NativeWriter
    from ..envs.kitchen import ALL_TASKS
    from ..progress import progress_bar
    from ..runs import Run
    from . import finish_collection, ordered_map, write_chunks

    if cfg.episodes < 1:
        raise ValueError("episodes must be >= 1")
    if not 1 <= cfg.min_tasks <= cfg.max_tasks <= len(ALL_TASKS):
        raise ValueError(f"need 1 <= min_tasks <= max_tasks <= {len(ALL_TASKS)}, got {cfg.min_tasks}, {cfg.max_tasks}")
    chunks = [(asdict(cfg), s, min(cfg.chunk, cfg.episodes - s)) for s in range(0, cfg.episodes, cfg.chunk)]
    path = Path(path)
    run_dir = Path(run_dir) if run_dir is not None else path.with_suffix(".collect")
    attrs = {"env": "nbdi/KitchenMKBL-v0", "generator": "nbdi collect kitchen", "config": asdict(cfg),
             "state": "30-d: robot joint positions (9) + object positions (21), from FrankaKitchen-v1",
             "observations59": "FrankaKitchen-v1 observation: robot qpos 9, robot qvel 9, object qpos 21, "
                               "object qvel 20",
             "tasks": list(ALL_TASKS)}
    t0 = time.perf_counter()
    per_task = {t: [0, 0] for t in ALL_TASKS}

    def row(i: int, meta: dict) -> dict:
        for t in meta["tasks"]:
            per_task[t][1] += 1
            per_task[t][0] += t in meta["completed"]
        return {"episode": i, "tasks": "|".join(meta["tasks"]), "completed": len(meta["completed"]),
                "success": int(meta["success"]), "length": meta["length"]}

    with Run(run_dir, cfg, overwrite=overwrite, resume=False) as run:
        run.log(f"collecting {cfg.episodes} kitchen episodes with {cfg.workers} worker(s) -> {path}")
        with ordered_map(_collect_chunk, chunks, cfg.workers) as results, NativeWriter(path, attrs=attrs) as writer:
            if progress:  # the bar moves only as chunks finish
                print(f"collect kitchen: the bar moves a chunk of {cfg.chunk} episodes at a time", file=sys.stderr)
            bar = progress_bar(total=cfg.episodes, desc="collecting kitchen", unit="ep", disable=not progress)
            lengths, n_success = write_chunks(results, writer, run, bar, row)
        seconds = time.perf_counter() - t0
        subtasks = {t: (c / n if n else None) for t, (c, n) in per_task.items()}
        return finish_collection(run, path, run_dir, lengths, n_success, seconds, {"subtask_success": subtasks})
