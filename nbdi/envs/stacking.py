"""Sparse block stacking on MuJoCo: a two-finger gripper in the vertical (y, z) plane stacks cubes.

The paper's third environment (SPiRL's block stacking, rebuilt: SPiRL's runs on robosuite and
mujoco-py). The model is ``assets/stacking.xml``: a table, invisible walls at its edges, a gripper
whose body slides in y and z (velocity servos, gravity compensated) with two fingers that squeeze
with a bounded force (position servos, 8 N each), and ``n_blocks`` cubes of side 8 cm that move in
the same plane (slide y, slide z, hinge about x). Control at 20.8 Hz (6 physics steps of 8 ms).

* ``nbdi/StackingData-v0``: 5 blocks at random positions on a 1.2 m table, random gripper start
  (the data environment of ``nbdi collect stacking``).
* ``nbdi/StackingSparse-v0``: the downstream task, 11 blocks in a row (y = -1.0, -0.8, ..., 1.0 m)
  on a 2.4 m table (SPiRL's ``SparseHighStack11StackEnvV0`` layout), 1,000 steps, reward at every
  step = :func:`stack_height`.

Action, in [-1, 1]^3: ``(dy, dz, grip)``: the gripper's velocity (1 = 0.6 m/s, 2.9 cm per step)
and the fingers' target: -1 fully open, +1 fully closed (on a block they stop and squeeze).

Observation (a Dict like the maze's): ``state`` = the gripper's (y, z, vy, vz, finger opening),
the same 5 numbers whatever the number of blocks, so that skills learnt on 5-block data run on the
11-block task; ``blocks`` = each block's (y, z, angle about x); ``view`` = the last two 32x32 RGB
frames of a 0.48 m window centred on the gripper, stacked on the channel axis (32, 32, 6),
rasterised from the poses with NumPy (:func:`rasterise_views`, batched) or, with
``view="mujoco"``, rendered by MuJoCo from a camera that follows the gripper.

``info["stack_height"]``: the height of the highest stack now; the episode's "blocks stacked"
(the paper's metric) is its value at the end, which ``info["score"]`` carries to ``nbdi rl``'s
evaluations and ``nbdi report`` (an environment's episode score: the last step's ``score``).
"""

from __future__ import annotations

import math
from functools import lru_cache
from importlib import resources
from typing import Optional

import gymnasium as gym
import numpy as np

BLOCK_HALF = 0.04  # half the side of a cube, m
FRAME_SKIP = 6  # physics steps of 8 ms per control step (a 6-block tower settles 0.8 mm; 4 ms: 0.2 mm, 2.1x slower)
MAX_SPEED = 0.6  # m/s at |action| = 1
FINGER_TRAVEL = 0.058  # each finger's joint range, m (0 = open)
FINGER_INNER_OPEN = 0.065  # a finger's inner face from the gripper's centre line when open, m
FINGER_HALF = (0.008, 0.04)  # a finger's half-size in (y, z), m
FINGER_DROP = 0.055  # the fingers' centre below the gripper's origin, m
PALM_HALF = (0.08, 0.015)
VIEW_SIZE = 32
VIEW_SPAN = 0.48  # metres across a view
UPRIGHT_TILT = math.radians(10)  # a block rests on a face when tilted less than this
LEVEL_TOLERANCE = 0.012  # m: a block's centre within this of a level's height rests on it
ROW_SPACING = 0.2  # the downstream row, and the smallest gap between random blocks' centres

# view colours (RGB)
SKY = (214, 222, 232)
TABLE = (140, 102, 64)
OUTSIDE = (70, 70, 76)
BLOCK = (242, 217, 89)
GRIPPER = (51, 77, 153)
PALETTE = np.array([SKY, TABLE, OUTSIDE, BLOCK, GRIPPER], np.uint8)


# ---------------------------------------------------------------- the MJCF model
def model_xml(n_blocks: int, table_half: float) -> str:
    """The shipped MJCF model with the table's size and ``n_blocks`` cubes filled in."""
    template = resources.files("nbdi.envs").joinpath("assets/stacking.xml").read_text()
    # bodies at the origin: a slide joint's qpos is then the block's (or the gripper's) y or z
    blocks = "\n".join(
        f'    <body name="block{i}">\n'
        f'      <joint name="block{i}_y" type="slide" axis="0 1 0"/>\n'
        f'      <joint name="block{i}_z" type="slide" axis="0 0 1"/>\n'
        f'      <joint name="block{i}_angle" type="hinge" axis="1 0 0"/>\n'
        f'      <geom name="block{i}" class="block"/>\n'
        f'    </body>' for i in range(n_blocks))
    return (template.replace("TABLE_HALF", f"{table_half:.4f}").replace("WALL_Y", f"{table_half + 0.01:.4f}")
            .replace("GRIP_Y", f"{table_half - 0.09:.4f}").replace("BLOCKS", blocks))


@lru_cache(maxsize=8)
def _compiled_xml(n_blocks: int, table_half: float) -> str:
    return model_xml(n_blocks, table_half)


def build_model(n_blocks: int, table_half: float) -> "mujoco.MjModel":  # noqa: F821
    import mujoco

    return mujoco.MjModel.from_xml_string(_compiled_xml(n_blocks, round(float(table_half), 4)))


# ---------------------------------------------------------------- the reward
def upright(angle: np.ndarray) -> np.ndarray:
    """Whether a cube rests on a face: its angle within ``UPRIGHT_TILT`` of a multiple of 90 degrees."""
    a = np.asarray(angle)
    return np.abs(np.mod(a + math.pi / 4, math.pi / 2) - math.pi / 4) <= UPRIGHT_TILT


def stack_levels(poses: np.ndarray) -> np.ndarray:
    """Each block's level in a supported stack: 0 for an upright block resting on the table, k for an
    upright block resting on a level-(k - 1) block (its centre within half a block of that block's
    centre in y, at the height of level k), -1 for any other block (held, tilted, leaning, falling)."""
    poses = np.asarray(poses, np.float64)
    y, z, ok = poses[:, 0], poses[:, 1], upright(poses[:, 2])
    level = np.full(len(poses), -1)
    level[ok & (np.abs(z - BLOCK_HALF) <= LEVEL_TOLERANCE)] = 0
    for k in range(1, len(poses)):
        below = np.flatnonzero(level == k - 1)
        if below.size == 0:
            break
        at_height = ok & (level < 0) & (np.abs(z - (2 * k + 1) * BLOCK_HALF) <= LEVEL_TOLERANCE)
        resting = np.abs(y[:, None] - y[below][None, :]).min(axis=1) < BLOCK_HALF
        level[at_height & resting] = k
    return level


def stack_height(poses: np.ndarray) -> int:
    """The sparse reward: the height of the highest supported stack of upright blocks, in blocks above
    its bottom block (a tower of 3 gives 2; a lone block, a held block or a tilted top block add
    nothing). SPiRL's rule is the lift of the top supported block over its block height; levels
    count the same thing in whole blocks."""
    return int(max(0, stack_levels(poses).max(initial=-1)))


# ---------------------------------------------------------------- views
def _view_grid(centres: np.ndarray, size: int, span: float) -> tuple[np.ndarray, np.ndarray]:
    """Pixel centres: y per column (B, W) and z per row (B, H), row 0 at the top."""
    offsets = (np.arange(size) + 0.5) * (span / size) - span / 2
    return centres[:, 0, None] + offsets[None, :], centres[:, 1, None] - offsets[None, :]


def rasterise_views(gripper: np.ndarray, blocks: np.ndarray, table_half: float, size: int = VIEW_SIZE,
                    span: float = VIEW_SPAN) -> np.ndarray:
    """(B, size, size, 3) uint8 frames of a ``span``-metre window centred on each gripper.

    ``gripper``: (B, 4) = (y, z, left finger joint, right finger joint); ``blocks``: (B, n, 3) poses
    (y, z, angle). A pixel takes the colour of the last shape (table, blocks, gripper) that contains
    its centre, on the sky."""
    gripper = np.asarray(gripper, np.float64).reshape(-1, 4)
    blocks = np.asarray(blocks, np.float64)
    # only the blocks that can reach some frame of the batch (in the 11-block row, two or three)
    reach = span / 2 + BLOCK_HALF * math.sqrt(2)
    near = (np.abs(blocks[:, :, :2] - gripper[:, None, :2]) < reach).all(axis=2).any(axis=0)
    blocks = blocks[:, near]
    py, pz = _view_grid(gripper, size, span)  # (B, W), (B, H)
    # a label per pixel (0 sky, 1 table, 2 outside, 3 block, 4 gripper), coloured once at the end
    on_table = np.abs(py) <= table_half  # (B, W)
    label = np.where(on_table[:, None, :], (pz < 0)[:, :, None].astype(np.uint8), np.uint8(2))
    if blocks.shape[1]:
        dy = py[:, None, None, :] - blocks[:, :, 0, None, None]  # (B, n, 1, W)
        dz = pz[:, None, :, None] - blocks[:, :, 1, None, None]  # (B, n, H, 1)
        c, s = np.cos(blocks[:, :, 2])[:, :, None, None], np.sin(blocks[:, :, 2])[:, :, None, None]
        # the pixel in the block's frame (rotated back by its angle)
        inside = (np.abs(c * dy + s * dz) <= BLOCK_HALF) & (np.abs(c * dz - s * dy) <= BLOCK_HALF)
        label[inside.any(axis=1)] = 3
    gy, gz = gripper[:, 0, None], gripper[:, 1, None]
    rel_y, rel_z = py - gy, pz - gz  # (B, W), (B, H)
    hand = (np.abs(rel_z) <= PALM_HALF[1])[:, :, None] & (np.abs(rel_y) <= PALM_HALF[0])[:, None, :]
    left, right = finger_centres(gripper[:, 2, None], gripper[:, 3, None])
    fingers_y = (np.abs(rel_y - left) <= FINGER_HALF[0]) | (np.abs(rel_y - right) <= FINGER_HALF[0])
    hand |= (np.abs(rel_z + FINGER_DROP) <= FINGER_HALF[1])[:, :, None] & fingers_y[:, None, :]
    label[hand] = 4
    return PALETTE[label]


def finger_centres(left_joint: np.ndarray, right_joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The fingers' centres in y relative to the gripper, from their joint positions."""
    offset = FINGER_INNER_OPEN + FINGER_HALF[0]
    return -offset + np.asarray(left_joint), offset + np.asarray(right_joint)


# ---------------------------------------------------------------- the environment
class StackingEnv(gym.Env):
    """Block stacking; see the module docstring. ``layout``: ``"random"`` (blocks at random
    positions at least ``ROW_SPACING`` apart) or ``"row"`` (the downstream row, centred)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 21}

    def __init__(self, n_blocks: int = 5, layout: str = "random", table_half: float = 0.6,
                 max_episode_steps: int = 500, view: str = "raster", frame_stack: int = 2,
                 random_gripper: bool = True, render_mode: Optional[str] = None, render_size: int = 256):
        import mujoco

        if layout not in ("random", "row"):
            raise ValueError(f"layout must be random or row, got '{layout}'")
        if view not in ("raster", "mujoco", "none"):
            raise ValueError(f"view must be raster, mujoco or none, got '{view}'")
        if layout == "row" and (n_blocks - 1) * ROW_SPACING / 2 + BLOCK_HALF > table_half:
            raise ValueError(f"{n_blocks} blocks {ROW_SPACING} m apart do not fit a table of half-width {table_half}")
        self.n_blocks, self.layout, self.table_half = int(n_blocks), layout, float(table_half)
        self.max_episode_steps, self.view_kind, self.frame_stack = int(max_episode_steps), view, int(frame_stack)
        self.random_gripper, self.render_mode, self.render_size = bool(random_gripper), render_mode, int(render_size)
        self.model = build_model(self.n_blocks, self.table_half)
        self.data = mujoco.MjData(self.model)
        self._mj = mujoco
        jnt = self.model.joint
        self._gripper_q = np.array([self.model.jnt_qposadr[jnt(n).id] for n in
                                    ("grip_y", "grip_z", "finger_left", "finger_right")])
        self._gripper_v = np.array([self.model.jnt_dofadr[jnt(n).id] for n in ("grip_y", "grip_z")])
        self._block_q = np.array([[self.model.jnt_qposadr[jnt(f"block{i}_{a}").id] for a in ("y", "z", "angle")]
                                  for i in range(self.n_blocks)], dtype=int).reshape(self.n_blocks, 3)
        spaces = {"state": gym.spaces.Box(-np.inf, np.inf, (5,), np.float32),
                  "blocks": gym.spaces.Box(-np.inf, np.inf, (self.n_blocks, 3), np.float32)}
        if view != "none":
            spaces["view"] = gym.spaces.Box(0, 255, (VIEW_SIZE, VIEW_SIZE, 3 * self.frame_stack), np.uint8)
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self._frames: list[np.ndarray] = []
        self._renderers: dict = {}
        self._t = 0

    # ------------------------------------------------------------------ state
    @property
    def gripper_joints(self) -> np.ndarray:
        """(y, z, left finger, right finger) joint positions."""
        return self.data.qpos[self._gripper_q].copy()

    @property
    def block_poses(self) -> np.ndarray:
        """(n_blocks, 3): each block's (y, z, angle about x)."""
        return self.data.qpos[self._block_q].copy()

    def finger_opening(self) -> float:
        """The gap between the fingers' inner faces, m."""
        left, right = self.data.qpos[self._gripper_q[2:]]
        return float(2 * FINGER_INNER_OPEN - left + right)

    def gripper_state(self) -> np.ndarray:
        q, v = self.data.qpos[self._gripper_q[:2]], self.data.qvel[self._gripper_v]
        return np.array([q[0], q[1], v[0], v[1], self.finger_opening()], np.float32)

    def initial_poses(self, rng: np.random.Generator) -> np.ndarray:
        """Block poses at reset: the row, or random positions at least ``ROW_SPACING`` apart."""
        n = self.n_blocks
        if self.layout == "row":
            y = (np.arange(n) - (n - 1) / 2) * ROW_SPACING
        else:
            # uniform over the placements whose centres are at least ROW_SPACING apart: sorted
            # uniform draws in the range left once the gaps are taken out, the gaps added back
            limit = self.table_half - 0.1
            free = 2 * limit - (n - 1) * ROW_SPACING
            if free < 0:
                raise ValueError(f"cannot place {n} blocks {ROW_SPACING} m apart on a table of half-width "
                                 f"{self.table_half}")
            y = -limit + np.sort(rng.uniform(0, free, n)) + np.arange(n) * ROW_SPACING
            y = rng.permutation(y)
        return np.stack([y, np.full(n, BLOCK_HALF), np.zeros(n)], axis=1)

    def _view(self) -> np.ndarray:
        if self.view_kind == "raster":
            g = self.gripper_joints
            return rasterise_views(g[None], self.block_poses[None], self.table_half)[0]
        return self._render_camera(VIEW_SIZE, follow=True)

    def _obs(self) -> dict:
        obs = {"state": self.gripper_state(), "blocks": self.block_poses.astype(np.float32)}
        if self.view_kind != "none":
            self._frames.append(self._view())
            del self._frames[:-self.frame_stack]
            while len(self._frames) < self.frame_stack:
                self._frames.insert(0, self._frames[0])
            obs["view"] = np.concatenate(self._frames, axis=-1)
        return obs

    def _info(self) -> dict:
        height = stack_height(self.block_poses)
        return {"stack_height": height, "score": float(height)}

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None) -> tuple[dict, dict]:
        """``options``: ``blocks`` (n, 3) poses and ``gripper`` (y, z) to start from instead of drawn ones."""
        super().reset(seed=seed)
        options = dict(options or {})
        self._mj.mj_resetData(self.model, self.data)
        poses = np.asarray(options["blocks"], np.float64) if "blocks" in options else self.initial_poses(
            self.np_random)
        if poses.shape != (self.n_blocks, 3):
            raise ValueError(f"options['blocks'] must have shape ({self.n_blocks}, 3), got {poses.shape}")
        if "gripper" in options:
            gripper = np.asarray(options["gripper"], np.float64)
        elif self.random_gripper:
            gripper = np.array([self.np_random.uniform(-1, 1) * (self.table_half - 0.2),
                                self.np_random.uniform(0.25, 0.4)])
        else:
            gripper = np.array([0.0, 0.3])
        self.data.qpos[self._block_q] = poses
        self.data.qpos[self._gripper_q[:2]] = gripper
        self._mj.mj_forward(self.model, self.data)
        self._t = 0
        self._frames = []
        # return_bound: the largest episode return (every block stacked at every step)
        return self._obs(), {**self._info(), "return_bound": float(self.n_blocks * self.max_episode_steps)}

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        a = np.clip(np.asarray(action, np.float64).reshape(3), -1.0, 1.0)
        target = (a[2] + 1) / 2 * FINGER_TRAVEL
        self.data.ctrl[:] = (a[0] * MAX_SPEED, a[1] * MAX_SPEED, target, -target)
        self._mj.mj_step(self.model, self.data, nstep=FRAME_SKIP)
        self._t += 1
        info = self._info()
        return self._obs(), float(info["stack_height"]), False, self._t >= self.max_episode_steps, info

    # ------------------------------------------------------------------ pictures
    def _render_camera(self, size: int, follow: bool) -> np.ndarray:
        # gymnasium's offscreen viewer picks its OpenGL backend from MUJOCO_GL when it is made
        # (mujoco.Renderer picks it when mujoco is first imported, often before anyone set it)
        import os

        from gymnasium.envs.mujoco.mujoco_rendering import OffScreenViewer

        mj = self._mj
        if size not in self._renderers:
            os.environ.setdefault("MUJOCO_GL", "egl")
            self._renderers[size] = OffScreenViewer(self.model, self.data, width=size, height=size)
        viewer = self._renderers[size]
        viewer.make_context_current()
        cam = viewer.cam
        cam.type, cam.azimuth, cam.elevation = mj.mjtCamera.mjCAMERA_FREE, 180.0, 0.0
        if follow:  # looking along -x at the gripper, VIEW_SPAN across at its distance (fovy 45)
            cam.lookat[:] = (0.0, *self.data.qpos[self._gripper_q[:2]])
            cam.distance = VIEW_SPAN / 2 / math.tan(math.radians(22.5))
        else:  # the whole table from the side, a little from above
            cam.lookat[:] = (0.0, 0.0, 0.2)
            cam.distance, cam.elevation = 1.15 * self.table_half / math.tan(math.radians(22.5)), -12.0
        return viewer.render(render_mode="rgb_array").copy()

    def render(self) -> Optional[np.ndarray]:
        if self.render_mode != "rgb_array":
            return None
        return self._render_camera(self.render_size, follow=False)

    def close(self) -> None:
        for viewer in self._renderers.values():
            viewer.close()
        self._renderers = {}
