"""A scripted expert for the seven FrankaKitchen-v1 subtasks, driving only ``env.step``.

The expert reads the simulator (joint positions, site poses, gravity torques) and writes
nothing to it: every effect on the world goes through the standard 9-d action. It works on a
private scratch ``MjData`` for kinematics (forward kinematics, Jacobians, inverse kinematics),
so that planning never touches the episode's state. The facts it relies on are in
``../shared/docs/kitchen-expert-notes.md``:

* **Servo inversion.** The env turns ``a`` into a position target ``q_obs + 2 a dt`` for servos
  with heavy joint damping, which reach about half of a commanded step. To move a joint by
  ``dq`` in one step the expert commands ``q + dq (1 + damping / (kp dt)) + qfrc_bias / kp``
  (the bias term holds the arm against gravity).
* **Damped least squares** on the Jacobian of a tool point 2.5 cm along the gripper's approach
  axis, with capped steps, an optional free rotation about one axis, joints at their limits
  frozen, and a weak pull toward the task's home posture in the null space.
* **Per-task home postures** (solved by full IK at construction) reached by joint-space moves:
  the start pose sits on joint 2's lower limit, from which IK cannot reach several handles.
* **Object-following grasps.** A door, drawer or knob is moved by commanding the tool to where
  the grasped handle will be when the object's joint is a little further along: the handle's
  pose at that joint value comes from the scratch model, so the hand follows the true arc.

A subtask is a list of *phases* (joint move, Cartesian move, gripper, follow a joint, carry the
kettle); :class:`KitchenExpert` runs them and reports when the subtask is done.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterator, Optional, Sequence

import mujoco
import numpy as np

if TYPE_CHECKING:
    from ..envs.kitchen import KitchenTaskEnv

ARM = slice(0, 7)
TOOL_OFFSET = 0.025  # m along the end-effector site's z (approach) axis
DT = 0.08  # s per env step (0.002 x frame_skip 40)
ACTION_SCALE = 2.0  # rad/s per unit action
FINGER_OPEN, FINGER_CLOSE = 1.0, -1.0


def rotvec(R: np.ndarray) -> np.ndarray:
    """The rotation vector (axis * angle) of a rotation matrix."""
    cos = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-6:
        return 0.5 * v
    if np.pi - angle < 1e-4:  # near pi: from the symmetric part
        axis = np.sqrt(np.maximum((np.diag(R) + 1.0) / 2.0, 0.0))
        i = int(np.argmax(axis))
        axis = (R[:, i] + R[i, :]) / 2.0
        axis[i] = axis[i] if axis[i] > 0 else -axis[i]
        return angle * axis / np.linalg.norm(axis)
    return angle * v / (2.0 * np.sin(angle))


def rot_about(axis: Sequence[float], angle: float) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def partial_turn(R: np.ndarray, fraction: float) -> np.ndarray:
    """The rotation ``R`` scaled to ``fraction`` of its angle (same axis)."""
    if fraction == 1.0:
        return R
    v = rotvec(R) * fraction
    angle = np.linalg.norm(v)
    return np.eye(3) if angle < 1e-12 else rot_about(v / angle, angle)


def frame(approach: Sequence[float], opening: Sequence[float]) -> np.ndarray:
    """A gripper orientation: its z axis along ``approach``, its y axis (finger opening) along the
    part of ``opening`` orthogonal to it."""
    z = np.asarray(approach, float)
    z = z / np.linalg.norm(z)
    y = np.asarray(opening, float) - np.dot(opening, z) * z
    y = y / np.linalg.norm(y)
    return np.stack([np.cross(y, z), y, z], axis=1)


class Kinematics:
    """Forward kinematics, Jacobians and IK of the arm's tool point on a scratch ``MjData``."""

    def __init__(self, model: mujoco.MjModel, bounds: Optional[np.ndarray] = None):
        """``bounds``: (7, 2) position limits of the env's controller (FrankaKitchen clips its
        targets to these; joint 6's lower one is 0, tighter than the model's)."""
        self.m = model
        self.d = mujoco.MjData(model)
        self.ee = model.site("end_effector").id
        self.body = model.site_bodyid[self.ee]
        self.lo = model.jnt_range[:7, 0].copy()
        self.hi = model.jnt_range[:7, 1].copy()
        if bounds is not None:
            self.lo = np.maximum(self.lo, bounds[:, 0])
            self.hi = np.minimum(self.hi, bounds[:, 1])
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    def set(self, qpos: np.ndarray, arm: Optional[np.ndarray] = None) -> None:
        self.d.qpos[:] = qpos
        if arm is not None:
            self.d.qpos[ARM] = arm
        mujoco.mj_kinematics(self.m, self.d)
        mujoco.mj_comPos(self.m, self.d)

    def tool(self) -> tuple[np.ndarray, np.ndarray]:
        R = self.d.site_xmat[self.ee].reshape(3, 3).copy()
        return self.d.site_xpos[self.ee] + TOOL_OFFSET * R[:, 2], R

    def site(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        i = self.m.site(name).id
        return self.d.site_xpos[i].copy(), self.d.site_xmat[i].reshape(3, 3).copy()

    def jacobian(self) -> np.ndarray:
        p, _ = self.tool()
        mujoco.mj_jac(self.m, self.d, self._jacp, self._jacr, p, self.body)
        return np.vstack([self._jacp[:, ARM], self._jacr[:, ARM]])

    def error(self, target_p: np.ndarray, target_R: np.ndarray, free_axis: Optional[np.ndarray] = None) -> np.ndarray:
        p, R = self.tool()
        e_rot = rotvec(target_R @ R.T) if target_R is not None else np.zeros(3)
        if free_axis is not None:
            a = np.asarray(free_axis, float)
            e_rot = e_rot - np.dot(e_rot, a) * a
        return np.concatenate([target_p - p, e_rot])

    def dls_step(self, q: np.ndarray, err: np.ndarray, *, rot_weight: float = 1.0, lam: float = 0.05,
                 home: Optional[np.ndarray] = None, home_gain: float = 0.02,
                 free_axis: Optional[np.ndarray] = None) -> np.ndarray:
        """One damped-least-squares joint step toward ``err`` (the Jacobian at the scratch state).
        Joints at a limit that the step would push further are frozen and the step re-solved."""
        J = self.jacobian()
        W = np.array([1, 1, 1, rot_weight, rot_weight, rot_weight], float)
        if free_axis is not None:  # drop the rotation rows' component along the free axis
            a = np.asarray(free_axis, float)
            P = np.eye(3) - np.outer(a, a)
            J = np.vstack([J[:3], P @ J[3:]])
        Jw, ew = J * W[:, None], err * W
        active = np.ones(7, bool)
        for _ in range(3):
            Ja = Jw[:, active]
            JJ = Ja @ Ja.T + lam ** 2 * np.eye(6)
            dq_a = Ja.T @ np.linalg.solve(JJ, ew)
            dq = np.zeros(7)
            dq[active] = dq_a
            if home is not None:  # null-space pull toward the home posture
                pinv = Ja.T @ np.linalg.solve(JJ, np.eye(6))
                null = np.eye(int(active.sum())) - pinv @ Ja
                dq[active] += null @ (home_gain * (home - q)[active])
            blocked = ((q + dq < self.lo + 1e-3) & (dq < 0)) | ((q + dq > self.hi - 1e-3) & (dq > 0))
            if not (blocked & active).any():
                break
            active &= ~blocked
        return np.clip(q + dq, self.lo + 1e-4, self.hi - 1e-4) - q

    def solve(self, qpos: np.ndarray, seed: np.ndarray, target_p: np.ndarray, target_R: np.ndarray, *,
              free_axis: Optional[np.ndarray] = None, iters: int = 300,
              home: Optional[np.ndarray] = None, tol: float = 2e-3) -> tuple[np.ndarray, float]:
        """Full IK from ``seed`` (the world's other joints from ``qpos``): (arm q, final error norm)."""
        q = np.array(seed, float)
        for _ in range(iters):
            self.set(qpos, q)
            err = self.error(target_p, target_R, free_axis)
            if np.linalg.norm(err[:3]) < tol and np.linalg.norm(err[3:]) < 10 * tol:
                break
            step = err.copy()
            n = np.linalg.norm(step[:3])
            if n > 0.05:
                step[:3] *= 0.05 / n
            q = q + self.dls_step(q, step, home=home, free_axis=free_axis, lam=0.1)
        self.set(qpos, q)
        err = self.error(target_p, target_R, free_axis)
        return q, float(np.linalg.norm(err[:3]) + 0.1 * np.linalg.norm(err[3:]))


@dataclass
class Servo:
    """The arm's actuation, read from the model: position gains and joint damping."""

    kp: np.ndarray
    damping: np.ndarray

    @classmethod
    def of(cls, model: mujoco.MjModel) -> "Servo":
        return cls(model.actuator_gainprm[:9, 0].copy(), model.dof_damping[:9].copy())

    def action(self, q_obs: np.ndarray, q: np.ndarray, bias: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """The arm's 7 actions that move it by ``dq`` (7,) in one env step, scaled down together
        (keeping the direction) where a joint would need more than the action range."""
        kp, damp = self.kp[ARM], self.damping[ARM]
        lead = dq * (1.0 + damp / (kp * DT))
        a = (q + lead + bias / kp - q_obs) / (ACTION_SCALE * DT)
        # the part of a that moves the arm (lead) is what gets scaled; hold + correction stays
        hold = (q + bias / kp - q_obs) / (ACTION_SCALE * DT)
        move = a - hold
        room = np.where(move > 0, 1.0 - hold, -1.0 - hold) / np.where(np.abs(move) > 1e-9, move, 1e-9)
        scale = min(1.0, float(np.min(np.where(np.abs(move) > 1e-9, np.maximum(room, 0.0), np.inf))))
        return np.clip(hold + scale * move, -1.0, 1.0)


@dataclass
class Style:
    """How one episode is driven (the dataset's variety): speed scales the Cartesian and joint
    step caps, jitter (m) offsets the approach waypoints, warm-up is a few random actions first,
    then a joint move to a start posture offset from the env's by ``start_posture`` rad (std per
    arm joint)."""

    speed: float = 1.0
    jitter: float = 0.0
    warmup_steps: int = 0
    start_posture: float = 0.0


class Controller:
    """Primitive motions as generators of actions; the driver steps the env with each yielded
    action and stores the new observation in ``self.obs`` before resuming the generator."""

    def __init__(self, env: KitchenTaskEnv, style: Style, rng: np.random.Generator):
        self.env = env
        self.model, self.data = env.sim
        self.kin = Kinematics(self.model, env.controller_bounds[ARM])
        self.servo = Servo.of(self.model)
        self.style, self.rng = style, rng
        self.obs: Optional[np.ndarray] = None  # the 30-d state; [:9] = the noisy observed robot qpos
        self.fingers = FINGER_OPEN
        self.canonical = False  # True only on the scene the home postures are solved on

    # ---------------------------------------------------------------- reading the world
    @property
    def q(self) -> np.ndarray:
        return self.data.qpos[ARM].copy()

    def site(self, name: str, **joints: float) -> tuple[np.ndarray, np.ndarray]:
        """A site's pose now, or with some joints set to other values (on the scratch model)."""
        qpos = self.data.qpos.copy()
        for joint, value in joints.items():
            qpos[self.model.jnt_qposadr[self.model.joint(joint).id]] = value
        self.kin.set(qpos)
        return self.kin.site(name)

    def joint(self, name: str) -> float:
        return float(self.data.qpos[self.model.jnt_qposadr[self.model.joint(name).id]])

    def tool(self) -> tuple[np.ndarray, np.ndarray]:
        self.kin.set(self.data.qpos)
        return self.kin.tool()

    def jitter(self, scale: float = 1.0) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, 3) * self.style.jitter * scale

    # ---------------------------------------------------------------- acting
    def action(self, dq: np.ndarray, fingers: Optional[float] = None) -> np.ndarray:
        if fingers is not None:
            self.fingers = fingers
        a = np.empty(9)
        a[ARM] = self.servo.action(self.obs[ARM], self.q, self.data.qfrc_bias[ARM].copy(), dq)
        a[7:] = self.fingers
        return a

    def hold(self, steps: int, fingers: Optional[float] = None) -> Iterator[np.ndarray]:
        q_hold = self.q
        for _ in range(steps):
            yield self.action(0.5 * (q_hold - self.q), fingers)

    def warmup(self, steps: int) -> Iterator[np.ndarray]:
        """Random smooth joint motions (the dataset's warm-up): small, so nothing is touched."""
        dq = np.zeros(7)
        for _ in range(steps):
            dq = 0.7 * dq + 0.3 * self.rng.normal(0.0, 0.03, 7)
            yield self.action(dq, FINGER_OPEN)

    def joint_move(self, q_goal: np.ndarray, *, fingers: Optional[float] = None, max_step: float = 0.06,
                   tol: float = 0.03, max_steps: int = 120) -> Iterator[np.ndarray]:
        q_goal = np.asarray(q_goal, float)
        for _ in range(max_steps):
            diff = q_goal - self.q
            n = np.abs(diff).max()
            if n < tol:
                return
            yield self.action(diff * min(1.0, max_step * self.style.speed / n), fingers)

    def move(self, p: np.ndarray, R: np.ndarray, *, fingers: Optional[float] = None, max_lin: float = 0.03,
             max_ang: float = 0.12,
             tol: float = 0.006, rot_tol: float = 0.06, free_axis: Optional[np.ndarray] = None, max_steps: int = 100,
             home: Optional[np.ndarray] = None) -> Iterator[np.ndarray]:
        """Cartesian move of the tool point to ``(p, R)`` by capped DLS steps. Gives up when the
        error has not shrunk by a millimetre in 10 steps (blocked by contact)."""
        p = np.asarray(p, float)
        history = []
        for _ in range(max_steps):
            self.kin.set(self.data.qpos)
            err = self.kin.error(p, R, free_axis)
            dist = float(np.linalg.norm(err[:3]))
            if dist < tol and np.linalg.norm(err[3:]) < rot_tol:
                return
            history.append(dist)
            if len(history) > 10 and history[-11] - dist < 1e-3:
                return
            yield self.action(self._dls(err, max_lin, max_ang, free_axis, home), fingers)

    def _dls(self, err, max_lin, max_ang, free_axis=None, home=None) -> np.ndarray:
        err = err.copy()
        lin, ang = max_lin * self.style.speed, max_ang * self.style.speed
        n = np.linalg.norm(err[:3])
        if n > lin:
            err[:3] *= lin / n
        n = np.linalg.norm(err[3:])
        if n > ang:
            err[3:] *= ang / n
        return self.kin.dls_step(self.q, err, home=home, free_axis=free_axis)

    def retreat(self, distance: float, max_steps: int = 15) -> Iterator[np.ndarray]:
        """Back the tool out along its approach axis, keeping its orientation."""
        tp, tR = self.tool()
        yield from self.move(tp - distance * tR[:, 2], tR, max_steps=max_steps)

    def grip(self, fingers: float, steps: int = 8) -> Iterator[np.ndarray]:
        yield from self.hold(steps, fingers)

    def follow_joint(self, joint: str, site: str, goal: float, *, until: Callable[[float], bool], lead: float,
                     rate: Optional[float] = None,
                     max_lin: float = 0.02, max_steps: int = 120, free_axis: Optional[np.ndarray] = None,
                     turn: float = 1.0) -> Iterator[np.ndarray]:
        """Move a grasped (or pushed) handle: the tool keeps its pose relative to ``site`` as at the
        start, aimed at where the site is when ``joint`` has the commanded value. The command
        advances toward ``goal`` by ``rate`` per step (default ``lead / 2``) but stays within ``lead``
        of the joint's actual value (a compliant grasp lags; a slipping one must not run away).
        ``turn`` < 1 turns the tool by that fraction of the handle's rotation only (a hinge door's
        handle swings further than the wrist can follow; the rest is taken up by the grasp).
        Stops when ``until()`` holds."""
        p0, R0 = self.site(site)
        tp, tR = self.tool()
        off_p = R0.T @ (tp - p0)  # the tool's position in the handle's frame
        cmd = self.joint(joint)
        sign = np.sign(goal - cmd)
        rate = lead / 2 if rate is None else rate
        history = []
        for _ in range(max_steps):
            if until():
                return
            now = self.joint(joint)
            history.append(now)
            if len(history) > 12 and abs(now - history[-13]) < 0.01:  # stuck: let the script go on
                return
            cmd = float(np.clip(cmd + sign * rate * self.style.speed, now - lead, now + lead))
            cmd = min(cmd, goal) if sign > 0 else max(cmd, goal)
            sp, sR = self.site(site, **{joint: cmd})
            self.kin.set(self.data.qpos)
            target_R = partial_turn(sR @ R0.T, turn) @ tR
            err = self.kin.error(sp + sR @ off_p, target_R, free_axis)
            yield self.action(self._dls(err, max_lin, 0.12, free_axis), None)


# ---------------------------------------------------------------------------- postures
NEUTRAL = np.array([0.148, -1.55, 1.844, -2.477, 0.26, 0.713, 1.595])  # the start pose, off joint 2's limit
_HOMES: dict[str, tuple[np.ndarray, bool]] = {}
CANONICAL_SEED = 0  # the kitchen reset the home postures are solved on
HOME_POSTURES = Path(__file__).with_name("kitchen_homes.json")  # solved once, shipped with the package


def _solve_home_on_canonical_scene(task: str) -> None:
    """Solve ``task``'s home posture on a fresh kitchen reset with :data:`CANONICAL_SEED` (the
    objects where every episode starts them, the waypoints without jitter) into the cache: the
    task's script is run on that kitchen up to its first action, which it yields only after
    :func:`home` has solved the posture."""
    from ..envs.kitchen import KitchenTaskEnv

    env = KitchenTaskEnv(tasks=[task])
    try:
        obs, _ = env.reset(seed=CANONICAL_SEED)
        c = Controller(env, Style(), np.random.default_rng(CANONICAL_SEED))
        c.obs, c.canonical = obs, True
        next(TASK_SCRIPTS[task](c))
    finally:
        env.close()


def solve_home_postures(tasks: Optional[Sequence[str]] = None) -> dict[str, tuple[np.ndarray, bool]]:
    """Every task's home posture solved on the canonical scene (seconds of IK search per task):
    ``{task: (posture, flipped)}``. What :data:`HOME_POSTURES` holds."""
    saved = dict(_HOMES)
    try:
        _HOMES.clear()
        for task in tasks or TASK_SCRIPTS:
            _solve_home_on_canonical_scene(task)
        return dict(_HOMES)
    finally:
        _HOMES.clear()
        _HOMES.update(saved)


def write_home_postures(path: Path = HOME_POSTURES) -> None:
    """Solve and write the shipped table (after a change to a task script's waypoints or to the
    search): ``python -c "from nbdi.collect.kitchen_expert import write_home_postures as w; w()"``."""
    from ..io import write_text_atomic

    table = {task: {"posture": [float(x) for x in q], "flipped": bool(flip)}
             for task, (q, flip) in solve_home_postures().items()}
    write_text_atomic(path, json.dumps(table, indent=1) + "\n")


def _load_home_postures() -> None:
    if HOME_POSTURES.exists():
        for task, row in json.loads(HOME_POSTURES.read_text()).items():
            _HOMES.setdefault(task, (np.asarray(row["posture"], float), bool(row["flipped"])))


def find_posture(kin: Kinematics, qpos: np.ndarray, waypoints: Sequence[tuple], *, near: np.ndarray,
                 free_axis: Optional[np.ndarray] = None, tries: int = 40, margin: float = 0.1,
                 seed: int = 0) -> tuple[np.ndarray, tuple]:
    """The posture for the first of ``waypoints`` (tool poses ``(p, R)``) from which IK can follow
    all of them: chains solved from random seeds (each waypoint from the previous solution);
    among the chains that reach every waypoint staying ``margin`` inside the joint limits, the
    one starting closest to ``near``. Returns the posture and its ranking key (smaller is better:
    any waypoint missed, limits too close, distance from ``near``)."""
    rng = np.random.default_rng(seed)
    best, best_key = None, None
    seeds = [near] + [rng.uniform(kin.lo + 0.1 * (kin.hi - kin.lo), kin.hi - 0.1 * (kin.hi - kin.lo))
                      for _ in range(tries)]
    for s in seeds:
        q, worst_err, room, first = np.array(s, float), 0.0, np.inf, None
        for p, R in waypoints:
            q, err = kin.solve(qpos, q, p, R, free_axis=free_axis, iters=200)
            first = q if first is None else first
            worst_err = max(worst_err, err)
            room = min(room, float(np.min(np.minimum(q - kin.lo, kin.hi - q))))
        key = (worst_err > 0.005, room < margin, float(np.linalg.norm(first - near)))
        if best_key is None or key < best_key:
            best, best_key = first, key
    return best, best_key


FLIP = np.diag([-1.0, -1.0, 1.0])  # half a turn about the approach axis: the same parallel-jaw grasp


def home(ctrl: Controller, task: str, waypoints: Sequence[tuple],
         free_axis: Optional[np.ndarray] = None) -> tuple[np.ndarray, bool]:
    """The task's home posture (IK for its first waypoint, from which the rest can be followed)
    and whether the grasp is taken flipped (fingers swapped: a half turn about the approach axis,
    which can keep the wrist away from its limits). Solved on the canonical scene, the same for
    every episode and process: read from :data:`HOME_POSTURES` (the search takes seconds per task),
    solved there for a task the table lacks. A posture solved on an episode's own scene would
    make the data depend on which episode a process ran first."""
    if task not in _HOMES and not ctrl.canonical:
        _load_home_postures()
    if task not in _HOMES:
        if not ctrl.canonical:
            _solve_home_on_canonical_scene(task)
        else:
            qpos = ctrl.data.qpos.copy()
            plain = find_posture(ctrl.kin, qpos, waypoints, near=NEUTRAL, free_axis=free_axis)
            flipped = find_posture(ctrl.kin, qpos, [(p, R @ FLIP) for p, R in waypoints], near=NEUTRAL,
                                   free_axis=free_axis)
            _HOMES[task] = (flipped[0], True) if flipped[1] < plain[1] else (plain[0], False)
    return _HOMES[task]


# ---------------------------------------------------------------------------- subtasks
# Gripper orientations (world): approach +y (into the kitchen), fingers opening along x: closes
# around a vertical bar.
FACE_VERTICAL_BAR = frame([0, 1, 0], [1, 0, 0])
UP = np.array([0.0, 0.0, 1.0])


def grasp_and_drag(c: Controller, task: str, site: str, joint: str, goal: float, *, stop: float, R: np.ndarray,
                   arc: Sequence[float], offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
                   free_axis: Optional[np.ndarray] = None, lead: float = 0.08,
                   rate: Optional[float] = None, max_lin: float = 0.015, pre: float = 0.08, push: bool = False,
                   turn: float = 1.0) -> Iterator[np.ndarray]:
    """Move an articulated object by its handle: to the task's home posture, approach the handle
    along the gripper's axis, close on it (or, ``push``, come with the fingers closed and push),
    follow the object's joint toward ``goal`` until it passes ``stop``, let go, back out.
    ``arc``: joint values at which the tool's pose is checked reachable for the home posture."""
    h, hR = c.site(site)
    grasp = h + np.asarray(offset, float)
    rel_p = hR.T @ (grasp - h)  # the tool's position in the handle's frame
    path = [(grasp - pre * R[:, 2], R), (grasp, R)]
    for value in arc:
        p, r = c.site(site, **{joint: value})
        path.append((p + r @ rel_p, partial_turn(r @ hR.T, turn) @ R))
    fingers = FINGER_CLOSE if push else FINGER_OPEN
    q_home, flip = home(c, task, path, free_axis=free_axis)
    if flip:
        R = R @ FLIP
        path = [(p, r @ FLIP) for p, r in path]
    yield from c.joint_move(q_home, fingers=fingers)
    yield from c.move(path[0][0] + c.jitter(), R, fingers=fingers)
    yield from c.move(grasp, R, max_lin=0.015, tol=0.004, fingers=fingers)
    if not push:
        yield from c.grip(FINGER_CLOSE, 6)
    past = (lambda: c.joint(joint) > stop) if goal > stop else (lambda: c.joint(joint) < stop)
    yield from c.follow_joint(joint, site, goal, until=past, lead=lead, rate=rate, max_lin=max_lin,
                              free_axis=free_axis, turn=turn)
    if not push:
        yield from c.grip(FINGER_OPEN, 4)
    yield from c.retreat(0.1)


def microwave(c: Controller) -> Iterator[np.ndarray]:
    # pull slowly (a friction grasp slips under a fast sideways pull); free rotation about the
    # vertical bar, so that the wrist need not turn with the door
    yield from grasp_and_drag(c, "microwave", "microhandle_site", "microwave", -0.75, stop=-0.6,
                              R=FACE_VERTICAL_BAR, arc=(-0.2, -0.4, -0.6, -0.7), free_axis=UP)


def slide_cabinet(c: Controller) -> Iterator[np.ndarray]:
    yield from grasp_and_drag(c, "slide cabinet", "slide_site", "slide_cabinet", 0.37, stop=0.25,
                              R=FACE_VERTICAL_BAR, arc=(0.1, 0.2, 0.3), lead=0.05, max_lin=0.02)


def hinge_cabinet(c: Controller) -> Iterator[np.ndarray]:
    R = FACE_VERTICAL_BAR
    yield from grasp_and_drag(c, "hinge cabinet", "hinge_site2", "right_hinge_cabinet", 1.45, stop=1.35,
                              R=R, arc=(0.3, 0.6, 0.9, 1.2, 1.4), turn=0.3, lead=0.15, rate=0.07, max_lin=0.025)


def _burner(c: Controller, task: str, knob: str, site: str):
    # the knob's grip is a vertical bar: grasp it and turn the wrist about the knob's axis; the
    # goal band is about -1.18 to -0.58, so the command leads the knob by little
    yield from grasp_and_drag(c, task, site, knob, -0.95, stop=-0.75, R=FACE_VERTICAL_BAR,
                              arc=(-0.3, -0.6, -0.9), offset=(0.0, -0.01, -0.03), lead=0.3, rate=0.1,
                              pre=0.07)


def bottom_burner(c: Controller) -> Iterator[np.ndarray]:
    yield from _burner(c, "bottom burner", "knob_Joint_2", "knob2_site")


def top_burner(c: Controller) -> Iterator[np.ndarray]:
    yield from _burner(c, "top burner", "knob_Joint_4", "knob4_site")


def light_switch(c: Controller) -> Iterator[np.ndarray]:
    # push the lever toward -x from its +x side, the fingers closed
    yield from grasp_and_drag(c, "light switch", "light_site", "light_switch", -0.7, stop=-0.6,
                              R=FACE_VERTICAL_BAR, arc=(-0.2, -0.4, -0.6), offset=(0.04, -0.01, 0.0),
                              lead=0.1, push=True)


def kettle(c: Controller) -> Iterator[np.ndarray]:
    """Grasp the handle bar (fingers above and below it), lift, carry onto the top-left burner
    (the goal), put it down, let go."""
    h, _ = c.site("kettle_site")
    R = frame([0, 1, 0], [0, 0, 1])
    goal = np.array([-0.23, 0.75, 1.62])
    base = c.data.qpos[23:26].copy()
    shift = goal - base
    lift = np.array([0.0, 0.0, 0.06])
    pre = h - 0.08 * R[:, 2]
    path = [(pre, R), (h, R), (h + lift, R), (h + lift + shift * [1, 0.5, 0], R), (h + lift + shift * [1, 1, 0], R),
            (h + shift + [0, 0, 0.01], R)]
    q_home, flip = home(c, "kettle", path)
    if flip:
        R = R @ FLIP
        path = [(p, r @ FLIP) for p, r in path]
        pre = path[0][0]
    yield from c.joint_move(q_home, fingers=FINGER_OPEN)
    yield from c.move(pre + c.jitter(), R)
    yield from c.move(h, R, max_lin=0.015, tol=0.004)
    yield from c.grip(FINGER_CLOSE, 10)
    for p, r in path[2:]:
        yield from c.move(p, r, max_lin=0.02, tol=0.01)
    yield from c.grip(FINGER_OPEN, 6)
    yield from c.retreat(0.1)


TASK_SCRIPTS = {"microwave": microwave, "kettle": kettle, "light switch": light_switch,
                "slide cabinet": slide_cabinet, "hinge cabinet": hinge_cabinet, "bottom burner": bottom_burner,
                "top burner": top_burner}


class KitchenExpert:
    """Runs subtask scripts in order on a :class:`~nbdi.envs.kitchen.KitchenTaskEnv`.

    ``act(obs)`` gives the next action for the latest observation (the 30-d state) or ``None``
    once the last subtask's script has finished.
    """

    def __init__(self, env: KitchenTaskEnv, tasks: Sequence[str], style: Optional[Style] = None,
                 rng: Optional[np.random.Generator] = None):
        unknown = [t for t in tasks if t not in TASK_SCRIPTS]
        if unknown:
            raise ValueError(f"kitchen expert: no script for {unknown}; known: {sorted(TASK_SCRIPTS)}")
        self.ctrl = Controller(env, style or Style(), rng if rng is not None else np.random.default_rng())
        self.tasks = list(tasks)
        self._script = self._run()
        self.current: Optional[str] = None

    def _run(self):
        c = self.ctrl
        if c.style.warmup_steps:
            yield from c.warmup(c.style.warmup_steps)
        if c.style.start_posture > 0:
            goal = np.clip(c.q + c.rng.normal(0.0, c.style.start_posture, 7), c.kin.lo + 0.05, c.kin.hi - 0.05)
            yield from c.joint_move(goal, fingers=FINGER_OPEN, tol=0.05, max_steps=40)
        for i, task in enumerate(self.tasks):
            self.current = task
            yield from TASK_SCRIPTS[task](c)
            # between subtasks, back through the start pose (near the robot, clear of every
            # object), cutting the corner: the next home move starts 0.3 rad before it
            last = i == len(self.tasks) - 1
            yield from c.joint_move(NEUTRAL, fingers=FINGER_OPEN, tol=0.03 if last else 0.3)
        self.current = None

    def act(self, obs: np.ndarray) -> Optional[np.ndarray]:
        self.ctrl.obs = np.asarray(obs, float)
        try:
            return next(self._script)
        except StopIteration:
            return None
