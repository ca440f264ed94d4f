"""How well a kitchen skill model reproduces its own demonstrations, open and closed loop.

The kitchen counterpart of ``stacking_closed_loop``. For the held-out episodes of a skill
model's data (those it did not train on), every H-step segment is encoded by the model's
posterior and decoded again:

* open loop: on the demonstration's own states, the decoded actions against the recorded ones
  (mean squared error and R^2, over the 9 action dimensions);
* closed loop: the episode's kitchen is reset from its recorded seed and task list, and each
  segment's posterior skill is executed from wherever the arm actually is (the decoder acting on
  the live 30-d state), the next segment's skill re-encoded from the demonstration: the arm's
  joint-space distance from the demonstrated path after 10 and 50 steps, and the subtasks
  completed against the demonstration's;
* the recorded executed actions replayed open loop from the same reset: the check that the reset
  reproduces the demonstration's scene (it must complete the demonstration's subtasks).

The kitchen's state holds positions only (no velocities), so the stacking copycat (a decoder
copying the action echoed in the velocity) has no direct path here; what the replay separates is
a decoder that cannot follow its own skills (nothing a prior or RL over those skills can fix)
from a prior that picks bad ones. Run from the repository root:

  python -m nbdi.experiments.studies.kitchen.closed_loop runs/kitchen_results/skills_spirl [--episodes 16]
"""

from __future__ import annotations

import numpy as np
import torch


def main(argv: list[str] | None = None) -> None:
    from ....envs.kitchen import KitchenTaskEnv
    from ....rl.executor import SkillExecutor
    from ..replay import encode
    from .replay import kitchen_live_action, kitchen_live_state, load_held_out

    folder, sk, ds, held_out = load_held_out(__doc__.split("\n\n")[0], "kitchen", argv)
    model, horizon = sk.model, sk.horizon
    decoder = SkillExecutor(model)
    sq_err, sq_dev, decoded, recorded = [], [], [], []
    at10, at50, done_live, done_replay, done_demo = [], [], [], [], []

    with torch.no_grad():
        for e in held_out:
            ep, meta = ds.episode(e), ds.metadata[e]
            states, actions = ep["observations"], ep["actions"]
            n = len(actions)
            for t in range(0, n - horizon + 1, horizon):  # open loop: full segments on the demo's states
                seg = slice(t, t + horizon)
                z, s, _ = encode(sk, states[seg], None, actions[seg])
                a, _ = model.decode(z, s, None)
                sq_err.append((a.numpy() - actions[seg]) ** 2)
                decoded.append(a.numpy().reshape(-1, actions.shape[1]))
                recorded.append(actions[seg])
                sq_dev.append((actions[seg] - actions.mean(0)) ** 2)
            env = KitchenTaskEnv(tasks=meta["tasks"], max_episode_steps=10_000)
            live, act = kitchen_live_state(sk, env), kitchen_live_action(ds, env)
            # the recorded executed actions from the same reset: the scene must be the demonstration's
            obs, info = env.reset(seed=int(meta["seed"]))
            for a in ep["executed_actions"]:
                obs, _, term, _, info = env.step(a)
                if term:
                    break
            done_replay.append(len(info["completed_tasks"]))
            # closed loop: the demonstration's own skills, executed from the live state
            obs, info = env.reset(seed=int(meta["seed"]))
            path = []
            for t in range(n):
                if t % horizon == 0:
                    seg = slice(t, min(n, t + horizon))
                    z = encode(sk, states[seg], None, actions[seg])[0].numpy()
                a, _ = decoder(z, sk.normaliser(live(obs)[None]), None)
                obs, _, term, _, info = env.step(act(a[0]))
                path.append(obs[:9])
                if term:
                    break
            dev = np.linalg.norm(np.asarray(path)[:-1] - states[1:len(path), :9], axis=1)
            at10.append(dev[:10].max())
            at50.append(dev[:50].max())
            done_live.append(len(info["completed_tasks"]))
            done_demo.append(len(meta["completed"]))
            env.close()
    err, var = np.concatenate(sq_err).mean(), np.concatenate(sq_dev).mean()
    print(f"{folder}: H {horizon}, {len(held_out)} held-out episodes")
    print(f"open loop: action MSE {err:.4f}, R^2 {1 - err / var:.3f}")
    dec, rec = np.concatenate(decoded)[:, :7], np.concatenate(recorded)[:, :7]
    slope = (dec * rec).sum(0) / (rec * rec).sum(0)  # least squares decoded = slope * recorded, per joint
    print(f"open loop: decoded arm actions against the recorded ones (least-squares slope per joint; "
          f"1 = no shrinkage): {np.round(slope, 3)}")
    print(f"\nsubtasks completed per episode: demonstrations {np.mean(done_demo):.2f}, their executed actions "
          f"replayed {np.mean(done_replay):.2f}, their own skills in closed loop {np.mean(done_live):.2f}")
    print(f"arm off the demonstrated path (joint space, median over episodes of the largest distance): "
          f"{np.median(at10):.3f} rad within 10 steps, {np.median(at50):.3f} rad within 50")


if __name__ == "__main__":
    main()
