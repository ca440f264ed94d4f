"""The scripted block-stacking expert: pick-and-place one tower, block by block.

Each placement runs the phases SPiRL's demonstrations have: rise to a carrying height above
everything, move over the block, descend with the fingers open, close, lift, carry over the
tower, descend until the block rests on the tower's top, release, rise. It reads the true
state (``env.gripper_joints``, ``env.block_poses``) and drives only ``env.step``. A block that
slips out of the fingers is picked up again (at most ``Style.retries`` times per placement).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..envs.stacking import BLOCK_HALF, FRAME_SKIP, MAX_SPEED, StackingEnv

GRASP_DZ = 0.065  # the gripper's origin above a block's centre when grasping it
CLEARANCE = 0.06  # a carried block's bottom over the highest top it passes


@dataclass
class Style:
    """How one demonstration moves: top speed (fraction of the action range), placement jitter (m),
    the steps spent closing and opening the fingers, and how often a slipped block is picked again."""

    speed: float = 0.8
    jitter: float = 0.005
    grip_steps: int = 6
    retries: int = 2


class StackingExpert:
    """Builds the tower ``order[0] <- order[1] <- ...`` (indices of ``env``'s blocks) where block
    ``order[0]`` stands. ``act()`` gives the next action; ``done`` once the last block is released and
    the gripper has risen; ``phase`` names what it is doing (for the data's metadata and tests)."""

    def __init__(self, env: StackingEnv, order: list[int], style: Style, rng: np.random.Generator):
        self.env, self.order, self.style, self.rng = env, list(order), style, rng
        self.placed = 0  # blocks placed on the tower so far
        self.retries_left = style.retries
        self.phase, self._timer = "rise", 0
        self.done = False
        self.failed = False
        self._jitter = 0.0

    # ------------------------------------------------------------------ geometry
    @property
    def tower_y(self) -> float:
        return float(self.env.block_poses[self.order[0], 0])

    @property
    def current(self) -> int:
        return self.order[self.placed + 1]

    def _carry_z(self) -> float:
        """The gripper's height that carries a block over every block's top with CLEARANCE to spare."""
        others = np.delete(self.env.block_poses[:, 1], self.current) if self.placed + 1 < len(self.order) else \
            self.env.block_poses[:, 1]
        top = float(others.max()) + BLOCK_HALF
        return top + CLEARANCE + BLOCK_HALF + GRASP_DZ

    def _move(self, target_y: float, target_z: float, grip: float) -> np.ndarray:
        y, z = self.env.gripper_joints[:2]
        per_step = MAX_SPEED * FRAME_SKIP * self.env.model.opt.timestep  # a full-scale action's step
        a = np.array([(target_y - y) / per_step, (target_z - z) / per_step]) * 0.7
        return np.array([*np.clip(a, -self.style.speed, self.style.speed), grip])

    def _at(self, target_y: float, target_z: float, tol: float = 0.004) -> bool:
        y, z = self.env.gripper_joints[:2]
        return abs(target_y - y) < tol and abs(target_z - z) < tol

    def _holding(self) -> bool:
        """The current block is between the fingers and at their height."""
        y, z = self.env.gripper_joints[:2]
        by, bz = self.env.block_poses[self.current, :2]
        closed_on_it = self.env.finger_opening() < 2.2 * BLOCK_HALF
        return abs(by - y) < BLOCK_HALF and abs(bz + GRASP_DZ - z) < 0.02 and closed_on_it

    # ------------------------------------------------------------------ the phases
    def act(self) -> np.ndarray:
        if self.done:
            return np.array([0.0, 0.0, -1.0])
        poses = self.env.block_poses
        open_, closed = -1.0, 1.0
        if self.phase == "rise":  # fingers open, straight up to the carrying height
            y = self.env.gripper_joints[0]
            z = self._carry_z()
            if self._at(y, z, tol=0.01):
                if self.placed + 1 >= len(self.order):
                    self.done = True
                    return np.array([0.0, 0.0, open_])
                self.phase = "approach"
            return self._move(y, z, open_)
        if self.phase == "approach":  # over the block to pick
            by = poses[self.current, 0]
            z = self._carry_z()
            if self._at(by, z, tol=0.006):
                self.phase = "descend"
            return self._move(by, z, open_)
        if self.phase == "descend":
            by, bz = poses[self.current, :2]
            if self._at(by, bz + GRASP_DZ):
                self.phase, self._timer = "close", 0
            return self._move(by, bz + GRASP_DZ, open_)
        if self.phase == "close":
            self._timer += 1
            by, bz = poses[self.current, :2]
            if self._timer >= self.style.grip_steps:
                self.phase = "lift"
            return self._move(by, bz + GRASP_DZ, closed)
        if self.phase == "lift":
            y = self.env.gripper_joints[0]
            z = self._carry_z()
            if not self._holding():
                return self._retry()
            if self._at(y, z, tol=0.01):
                self.phase = "carry"
                self._jitter = float(self.rng.uniform(-1, 1) * self.style.jitter)
            return self._move(y, z, closed)
        if self.phase == "carry":  # over the tower
            if not self._holding():
                return self._retry()
            ty = self.tower_y + self._jitter
            z = self._carry_z()
            if self._at(ty, z, tol=0.005):
                self.phase, self._timer = "lower", 0
            return self._move(ty, z, closed)
        if self.phase == "lower":  # until the block rests on the tower's top (a few mm above its level)
            if not self._holding():
                return self._retry()
            level = self.placed + 1
            ty = self.tower_y + self._jitter
            z = (2 * level + 1) * BLOCK_HALF + 0.003 + GRASP_DZ
            self._timer += 1
            # resting on the tower stops the descent a little short of the target: release then too
            if self._at(ty, z, tol=0.003) or self._timer > 40:
                self.phase, self._timer = "release", 0
            return self._move(ty, z, closed)
        if self.phase == "release":
            self._timer += 1
            if self._timer >= self.style.grip_steps:
                self.placed += 1
                self.retries_left = self.style.retries
                self.phase = "rise"
            return np.array([0.0, 0.0, open_])
        raise RuntimeError(f"unknown phase {self.phase}")

    def _retry(self) -> np.ndarray:
        """The block slipped: open, rise and pick it again where it lies (or give up)."""
        if self.retries_left <= 0:
            self.failed = self.done = True
            return np.array([0.0, 0.0, -1.0])
        self.retries_left -= 1
        self.phase = "rise"
        return np.array([0.0, 0.0, -1.0])
