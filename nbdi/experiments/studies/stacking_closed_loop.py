"""How well a stacking skill model reproduces its own demonstrations, open and closed loop.

For the held-out episodes of a skill model's data (those it did not train on), every H-step
segment is encoded by the model's posterior and decoded again:

* open loop: on the demonstration's own states, the decoded actions against the recorded ones
  (mean squared error and R^2 per action dimension: dy, dz, grip);
* closed loop: the episode's scene is reset from its recorded seed, and each segment's posterior
  skill is executed from wherever the gripper actually is (the decoder acting on the live
  observation), the next segment's skill re-encoded from the demonstration: the gripper's
  distance from the demonstrated path after 10 and 50 steps, and the tower built against the
  demonstration's;
* the same closed loop with the gripper's velocity in the decoder's input replaced by the
  demonstration's at that step: the velocity is the previous action's echo, so a decoder that
  leans on it (copying the action it sees in the velocity, the behaviour-cloning "copycat")
  feeds its own errors back in closed loop, and this replay shows how much of the drift that is.

A decoder that cannot follow its own demonstrations' skills cannot be rescued by its prior or
by RL over those skills. Run from the repository root:

  python -m nbdi.experiments.studies.stacking_closed_loop runs/stacking_results/skills_spirl [--episodes 16]
"""

from __future__ import annotations

import numpy as np
import torch


def stacked_views(frames: np.ndarray) -> np.ndarray:
    """The observation's two-frame views ``[previous, current]`` from one frame per step."""
    return np.concatenate([np.concatenate([frames[:1], frames[:-1]]), frames], axis=-1)


def main(argv: list[str] | None = None) -> None:
    from ...envs.stacking import StackingEnv
    from ...rl.executor import SkillExecutor
    from .replay import encode, load_held_out

    folder, sk, ds, held_out, _ = load_held_out(__doc__.split("\n\n")[0], "stacking", argv)
    model, horizon = sk.model, sk.horizon
    decoder = SkillExecutor(model)
    env = StackingEnv(n_blocks=int(ds.episode(held_out[0])["blocks"].shape[1]), max_episode_steps=10_000)
    sq_err, sq_dev, demo_built = [], [], []
    closed = {"live": ([], [], []), "velocity from the demonstration": ([], [], [])}  # at 10, at 50, built

    with torch.no_grad():
        for e in held_out:
            ep, meta = ds.episode(e), ds.metadata[e]
            states, actions, views = ep["observations"], ep["actions"], stacked_views(ep["images"])
            n = len(actions)
            # open loop: every full segment on the demonstration's own states
            for t in range(0, n - horizon + 1, horizon):
                z, s, v = encode(sk, states[t:t + horizon], views[t:t + horizon], actions[t:t + horizon])
                a, _ = model.decode(z, s, v)
                sq_err.append((a.numpy() - actions[t:t + horizon]) ** 2)
                sq_dev.append((actions[t:t + horizon] - actions.mean(0)) ** 2)
            # closed loop: the demonstration's skills, executed from the live state
            for variant, (at10, at50, built) in closed.items():
                obs, info = env.reset(seed=int(meta["seed"]))
                path = []
                for t in range(n):
                    if t % horizon == 0:
                        seg = slice(t, min(n, t + horizon))
                        z = encode(sk, states[seg], views[seg], actions[seg])[0].numpy()
                    state = obs["state"].astype(np.float32)
                    if variant != "live":
                        state = np.concatenate([state[:2], states[t, 2:4], state[4:]])  # (y, z, vy, vz, opening)
                    a, _ = decoder(z, sk.normaliser(state[None]), obs["view"][None])
                    obs, _, _, _, info = env.step(np.clip(a[0], -1.0, 1.0))
                    path.append(obs["state"][:2])
                dev = np.linalg.norm(np.asarray(path)[:-1] - states[1:, :2], axis=1)
                at10.append(dev[:10].max())
                at50.append(dev[:50].max())
                built.append(info["stack_height"])
            demo_built.append(meta["final_stack_height"])
    err, var = np.concatenate(sq_err).mean(0), np.concatenate(sq_dev).mean(0)
    print(f"{folder}: H {horizon}, {len(held_out)} held-out episodes")
    print("| | dy | dz | grip |\n|---|---|---|---|")
    print("| open loop: action MSE | " + " | ".join(f"{x:.4f}" for x in err) + " |")
    print("| open loop: R^2 | " + " | ".join(f"{x:.3f}" for x in 1 - err / var) + " |")
    print(f"\nclosed loop, the demonstrations' own skills (median over episodes of the gripper's largest distance "
          f"from the demonstrated path; blocks stacked, demonstrations {np.mean(demo_built):.2f}):\n")
    print("| decoder input | off path, 10 steps | off path, 50 steps | blocks stacked |\n|---|---|---|---|")
    for variant, (at10, at50, built) in closed.items():
        print(f"| {variant} | {np.median(at10) * 100:.1f} cm | {np.median(at50) * 100:.1f} cm | {np.mean(built):.2f} |")


if __name__ == "__main__":
    main()
