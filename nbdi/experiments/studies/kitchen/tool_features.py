"""Kitchen skills on a state with the tool's pose relative to every handle: do they follow their skills?

The paper's 30-d kitchen state holds joint angles: how far the gripper is from a handle is a
nonlinear function of nine of them (the arm's forward kinematics), so a decoder that has only seen
the expert on its path has no direct way to see, let alone correct, a slip of a centimetre. This
experiment appends 30 task-space features computed from the same 30 numbers by MuJoCo's forward
kinematics (nothing the state does not determine): the tool point (3), its approach and
finger-opening axes (6), and the vector from the tool to each of the seven handles (21), giving a
60-d state. ``make-data`` writes a copy of a kitchen dataset with that state; fit skills on it with
``nbdi skills fit`` as usual; the replay scripts (``closed_loop``,
``subtask_replay``) recognise a 60-d model and feed it the same features live.

  python -m nbdi.experiments.studies.kitchen.tool_features make-data runs/kitchen_results/data.h5 \
      runs/kitchen_tool/data.h5
"""

from __future__ import annotations

from typing import Any

import numpy as np

TASK_HANDLE = {"microwave": "microhandle_site", "kettle": "kettle_site", "light switch": "light_site",
               "slide cabinet": "slide_site", "hinge cabinet": "hinge_site2", "bottom burner": "knob2_site",
               "top burner": "knob4_site"}
HANDLES = tuple(TASK_HANDLE.values())
TOOL_OFFSET = 0.025  # the tool point along the end effector's approach axis (the expert's IK point)
STATE_DIM = 60


class ToolFeatures:
    """Forward kinematics of the kitchen on a scratch ``MjData``: 30-d states -> 30 features."""

    def __init__(self, model: Any):
        import mujoco

        self.mujoco, self.model, self.data = mujoco, model, mujoco.MjData(model)
        self.tool = model.site("end_effector").id
        self.handles = [model.site(h).id for h in HANDLES]

    def __call__(self, states: np.ndarray) -> np.ndarray:
        states = np.atleast_2d(np.asarray(states, np.float64))
        out = np.empty((len(states), 30), np.float32)
        for i, s in enumerate(states):
            self.data.qpos[:30] = s[:30]
            self.mujoco.mj_kinematics(self.model, self.data)
            R = self.data.site_xmat[self.tool].reshape(3, 3)
            p = self.data.site_xpos[self.tool] + TOOL_OFFSET * R[:, 2]
            rel = self.data.site_xpos[self.handles] - p
            out[i] = np.concatenate([p, R[:, 2], R[:, 1], rel.ravel()])
        return out

    def state(self, state30: np.ndarray) -> np.ndarray:
        """The 60-d state of one 30-d state (or a batch)."""
        s = np.atleast_2d(state30)
        return np.concatenate([s.astype(np.float32), self(s)], axis=1).reshape(*np.shape(state30)[:-1], STATE_DIM)


def kitchen_model() -> Any:
    from ....envs.kitchen import KitchenTaskEnv

    env = KitchenTaskEnv()
    model = env.sim[0]
    return model


def rewrite(f: Any, attrs: dict) -> None:
    """The dataset's 30-d states replaced by the 60-d ones (``make-data``)."""
    feats = ToolFeatures(kitchen_model())
    for key in ("steps/observations", "final/observations"):
        s30 = f[key][...]
        del f[key]
        f[key] = feats.state(s30)
    attrs["state"] = ("60-d: the paper's 30-d kitchen state + the tool point, its approach and opening axes and "
                      "the vectors from the tool to the 7 handles (nbdi.experiments.studies.kitchen.tool_features)")



def main(argv: list[str] | None = None) -> None:
    """``make-data SRC DST``: a copy of the kitchen dataset SRC with the 60-d state."""
    from .derive import derive_kitchen_dataset  # (local: only the command line needs it)

    derive_kitchen_dataset(__doc__.split("\n\n")[0], "the 60-d state", rewrite, argv)


if __name__ == "__main__":
    main()
