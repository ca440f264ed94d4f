"""A small built-in demonstration set with a known decision point: the T-junction.

A point agent walks up a vertical corridor from ``(0, 0)`` to the junction at ``(0, stem)``,
then turns left or right (chosen at random per episode) and walks to the end of that arm at
``(-arm, stem)`` or ``(+arm, stem)``. Actions are unit-speed velocity commands plus Gaussian
noise. Observations are agent-centred, like the paper's maze views: the previous velocity
``(vx, vy)`` and the distances to the walls left, right, up and down (clipped at
``sensor_range``); the position is kept as the extra key ``positions``. Corridor and arm steps
look alike episode after episode; the junction, open on both sides, is seen once per episode
and is where the action distribution splits: the place a novelty module must find.
With ``images=True`` each step also carries a 32x32 RGB top-down view (walls grey, floor black,
agent white) so image pipelines can be exercised without an environment.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .dataset import TrajectoryDataset

IMAGE_SIZE = 32


CORRIDOR_HALF_WIDTH = 1.0


def wall_distances(positions: np.ndarray, stem: float, arm: float, sensor_range: float = 3.0) -> np.ndarray:
    """Distances ``(T, 4)`` to the walls left, right, up, down of the T map (corridor and arms
    2 wide), clipped at ``sensor_range``."""
    x, y = positions[:, 0], positions[:, 1]
    hw = CORRIDOR_HALF_WIDTH
    in_arm = y >= stem - hw  # the horizontal bar of the T spans y in [stem - hw, stem + hw]
    left = np.where(in_arm, x + arm + hw, x + hw)
    right = np.where(in_arm, arm + hw - x, hw - x)
    up = stem + hw - y
    down = np.where(np.abs(x) <= hw, y + hw, y - (stem - hw))
    return np.clip(np.stack([left, right, up, down], axis=1), 0.0, sensor_range)


def t_junction_episode(rng: np.random.Generator, *, stem: float = 10.0, arm: float = 6.0,
                       speed: float = 0.5, noise: float = 0.05,
                       sensor_range: float = 3.0) -> tuple[dict[str, np.ndarray], dict]:
    """One episode; returns ``(steps, metadata)`` with ``metadata['turn']`` = ``-1`` or ``+1``."""
    turn = int(rng.choice([-1, 1]))
    n_up = int(np.ceil(stem / speed))
    n_side = int(np.ceil(arm / speed))
    direction = np.concatenate([np.tile([0.0, 1.0], (n_up, 1)), np.tile([float(turn), 0.0], (n_side, 1))])
    actions = (direction + noise * rng.standard_normal(direction.shape)).astype(np.float32)
    velocity = speed * actions
    positions = np.concatenate([[[0.0, 0.0]], np.cumsum(velocity, axis=0)[:-1]])
    prev_velocity = np.concatenate([[[0.0, 0.0]], velocity[:-1]])
    observations = np.concatenate([prev_velocity, wall_distances(positions, stem, arm, sensor_range)],
                                  axis=1).astype(np.float32)
    return ({"observations": observations, "actions": actions, "positions": positions.astype(np.float32)},
            {"turn": turn, "junction_step": n_up})


def render_views(positions: np.ndarray, *, stem: float = 10.0, arm: float = 6.0) -> np.ndarray:
    """Top-down views ``(T, 32, 32, 3) uint8`` of the T map with the agent, vectorised over T."""
    size = IMAGE_SIZE
    extent = max(stem, arm) + 2.0
    ys, xs = np.mgrid[0:size, 0:size]
    wx = (xs + 0.5) / size * 2 * extent - extent  # world x of each pixel
    wy = extent * 2 - (ys + 0.5) / size * 2 * extent - 1.0
    floor = ((np.abs(wx) < 1.0) & (wy > -1.0) & (wy < stem + 1.0)) | (
        (np.abs(wy - stem) < 1.0) & (np.abs(wx) < arm + 1.0))
    base = np.where(floor[..., None], 0, 128).astype(np.uint8)
    base = np.broadcast_to(base, (size, size, 3))
    views = np.repeat(base[None], len(positions), axis=0).copy()
    px = np.clip(((positions[:, 0] + extent) / (2 * extent) * size).astype(int), 0, size - 1)
    py = np.clip(((extent * 2 - 1.0 - positions[:, 1]) / (2 * extent) * size).astype(int), 0, size - 1)
    views[np.arange(len(positions)), py, px] = 255
    return views


def make_t_junction_dataset(n_episodes: int = 100, seed: int = 0, *, images: bool = False,
                            **kwargs: Any) -> TrajectoryDataset:
    rng = np.random.default_rng(seed)
    episodes, metadata = [], []
    for _ in range(n_episodes):
        ep, meta = t_junction_episode(rng, **kwargs)
        if images:
            ep["images"] = render_views(ep["positions"])
        episodes.append(ep)
        metadata.append(meta)
    return TrajectoryDataset.from_episodes(
        episodes, metadata=metadata, attrs={"format": "memory", "generator": "t_junction", "seed": seed})
