"""Kitchen skills on actions without the arm's holding term: does the sag go away?

FrankaKitchen-v1's arm is a position servo re-based on the observed joint positions at every step
(``ctrl = q_obs + 2 dt a``) with no gravity compensation: zero action lets the arm sag about 6 mm
per step, so every action the expert sends carries a posture-dependent holding term (the gravity
and Coriolis torque over the servo gain, ``qfrc_bias / kp``, in action units), and any error a
decoder makes in that term is integrated step after step. The near misses of
``subtask_replay`` leave the tool about 2 cm below the demonstration's.

This experiment moves the holding term out of what the skills must produce: the dataset's arm
actions become ``a - hold(s)`` (``make-data``; ``hold`` from MuJoCo's ``qfrc_bias`` at the recorded
positions and velocities of the 59-d observation), and at run time the replay scripts add the
live ``hold`` back (from the simulator's own ``qfrc_bias``) to the decoded action before
stepping. The policy then commands motion; holding still is action 0.

  python -m nbdi.experiments.studies.kitchen.hold_actions make-data runs/kitchen_results/data.h5 \
      runs/kitchen_hold/data.h5
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

ARM = slice(0, 7)
MARK = "arm actions less the holding term qfrc_bias / kp (nbdi.experiments.studies.kitchen.hold_actions)"


def servo_gain(model: Any) -> np.ndarray:
    return model.actuator_gainprm[:7, 0].copy()


def hold_from_observations(model: Any, obs59: np.ndarray) -> np.ndarray:
    """(n, 7) holding actions at recorded 59-d observations (robot qpos 9, qvel 9, objects 21, 20)."""
    import mujoco

    from ....collect.kitchen_expert import ACTION_SCALE, DT

    data = mujoco.MjData(model)
    kp = servo_gain(model)
    out = np.empty((len(obs59), 7), np.float32)
    for i, o in enumerate(np.asarray(obs59, np.float64)):
        data.qpos[:9], data.qvel[:9] = o[:9], o[9:18]
        data.qpos[9:30], data.qvel[9:29] = o[18:39], o[39:59]
        mujoco.mj_forward(model, data)
        out[i] = data.qfrc_bias[ARM] / kp / (ACTION_SCALE * DT)
    return out


def live_hold(env: Any) -> Callable[[], np.ndarray]:
    """The holding action of the kitchen's current state (the simulator's own ``qfrc_bias``)."""
    from ....collect.kitchen_expert import ACTION_SCALE, DT

    model, data = env.sim
    kp = servo_gain(model)

    def hold() -> np.ndarray:
        h = np.zeros(9, np.float32)
        h[ARM] = data.qfrc_bias[ARM] / kp / (ACTION_SCALE * DT)
        return h

    return hold


def rewrite(f: Any, attrs: dict) -> None:
    """The dataset's arm actions less the holding term (``make-data``)."""
    from ....envs.kitchen import KitchenTaskEnv

    actions = f["steps/actions"][...]
    hold = hold_from_observations(KitchenTaskEnv().sim[0], f["steps/observations59"][...])
    actions[:, ARM] -= hold
    f["steps/actions"][...] = actions
    attrs["actions"] = MARK
    print(f"holding term per arm joint: mean {np.round(hold.mean(0), 3)}, std {np.round(hold.std(0), 3)}")



def main(argv: list[str] | None = None) -> None:
    """``make-data SRC DST``: a copy of the kitchen dataset SRC with the arm's holding term taken out of its actions."""
    from .derive import derive_kitchen_dataset  # (local: only the command line needs it)

    derive_kitchen_dataset(__doc__.split("\n\n")[0], "the arm's holding term taken out of its actions", rewrite, argv)


if __name__ == "__main__":
    main()
