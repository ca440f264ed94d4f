"""Where a kitchen skill model loses its own demonstrations: each subtask replayed on its own.

``closed_loop`` runs a demonstration's posterior skills from the reset to the end, so
one early slip (the expert's random start-up motions, a missed handle) fails every later subtask.
This script starts each subtask on the demonstration's own path instead: the kitchen is reset from
the episode's recorded seed and the recorded executed actions are replayed up to a start step, then
the demonstration's posterior skills (each H-step segment from the start step on, encoded from the
demonstration) act from the live state until the subtask counts or twice its demonstrated duration
(at least 2 H steps) has passed. Start steps:

* the first subtask: from the reset (step 0, through the start-up motions) and from the end of the
  start-up motions (``style.warmup_steps``);
* every later subtask: the step after the demonstration completed the one before.

Printed: per subtask name, how often the skills complete it from the demonstration's start, with
the mean number of steps they took against the demonstration's; and for the failed attempts, how
close the tool came to the subtask's handle (forward kinematics, ``tool_features``).
Run from the repository root:

  python -m nbdi.experiments.studies.kitchen.subtask_replay runs/kitchen_results/skills_spirl [--episodes 16]
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import torch


def main(argv: list[str] | None = None) -> None:
    from ....envs.kitchen import KitchenTaskEnv
    from ....rl.executor import SkillExecutor
    from ..replay import encode
    from .replay import kitchen_live_action, kitchen_live_state, load_held_out
    from .tool_features import HANDLES, TASK_HANDLE, ToolFeatures, kitchen_model

    folder, sk, ds, held_out = load_held_out(__doc__.split("\n\n")[0], "kitchen", argv)
    horizon = sk.horizon
    decoder = SkillExecutor(sk.model)
    # name -> (done, steps, demo steps, closest approach to the handle: skills, demonstration,
    #          the handle's offset from the tool at the skills' closest approach less the demonstration's)
    outcome: dict[str, list[tuple]] = defaultdict(list)

    def attempt(env: KitchenTaskEnv, seed: int, ep: dict, start: int, target: int, budget: int, handle: int
                ) -> tuple[bool, int, float, np.ndarray]:
        """Replay the recorded actions to ``start``, then the posterior skills until the ``target``-th
        ordered subtask counts or ``budget`` steps pass: ``(done, steps, closest approach of the tool
        to the subtask's handle, the tool-to-handle vector there)``."""
        obs, info = env.reset(seed=seed)
        for a in ep["executed_actions"][:start]:
            obs, _, _, _, info = env.step(a)
        states, actions, n = ep["observations"], ep["actions"], len(ep["actions"])
        closest, offset = np.inf, np.zeros(3)
        for k in range(budget):
            t = start + k
            if k % horizon == 0:
                seg = slice(min(t, n - 1), min(n, t + horizon))
                z = encode(sk, states[seg], None, actions[seg])[0].numpy()
            a, _ = decoder(z, sk.normaliser(live(obs)[None]), None)
            obs, _, term, _, info = env.step(act(a[0]))
            rel = tool(obs[:30])[0, handle]
            if np.linalg.norm(rel) < closest:
                closest, offset = float(np.linalg.norm(rel)), rel
            if len(info["completed_tasks"]) >= target:
                return True, k + 1, closest, offset
            if term:
                break
        return False, budget, closest, offset

    feats = ToolFeatures(kitchen_model())

    def tool(state30: np.ndarray) -> np.ndarray:
        """(n, 7, 3): the vectors from the tool to each handle (forward kinematics)."""
        return feats(state30)[:, 9:].reshape(-1, len(HANDLES), 3)

    with torch.no_grad():
        for e in held_out:
            ep, meta = ds.episode(e), ds.metadata[e]
            env = KitchenTaskEnv(tasks=meta["tasks"], max_episode_steps=10_000)
            live, act = kitchen_live_state(sk, env), kitchen_live_action(ds, env)
            counted = ep["completed_tasks"].sum(1)  # ordered subtasks counted by each step
            ends = [int(np.argmax(counted >= k + 1)) + 1 for k in range(int(counted.max()))]
            if not ends:  # the demonstration completed nothing: no subtask to replay
                env.close()
                continue
            warmup = int(meta["style"].get("warmup_steps", 0))
            starts = [(0, "from reset"), (warmup, "after start-up")] + [(ends[k - 1], "") for k in range(1, len(ends))]
            for i, (start, how) in enumerate(starts):
                k = max(0, i - 1)  # the subtask this attempt is for (0-based)
                demo_steps = ends[k] - start
                handle = HANDLES.index(TASK_HANDLE[meta["tasks"][k]])
                done, steps, closest, offset = attempt(env, int(meta["seed"]), ep, start, k + 1,
                                               max(2 * demo_steps, 2 * horizon), handle)
                demo_path = tool(ep["observations"][start:ends[k], :30])[:, handle]
                demo_dist = np.linalg.norm(demo_path, axis=1)
                name = meta["tasks"][k] + (f" ({how})" if how else "")
                outcome[name].append((done, steps, demo_steps, closest, float(demo_dist.min()),
                                      offset - demo_path[np.argmin(demo_dist)]))
            env.close()
    print(f"{folder}: H {horizon}, {len(held_out)} held-out episodes; each subtask from the demonstration's start")
    print("| subtask | attempts | completed by the skills | steps taken / demonstration's (completed) |")
    print("|---|---|---|---|")
    for name in sorted(outcome):
        rows = np.array([r[:3] for r in outcome[name]], dtype=float)
        ok = rows[:, 0] > 0
        took = f"{rows[ok, 1].mean():.0f} / {rows[ok, 2].mean():.0f}" if ok.any() else "-"
        print(f"| {name} | {len(rows)} | {ok.mean():.2f} | {took} |")
    for how in ("from reset", "after start-up", None):
        rows = [r for k, v in outcome.items() if (f"({how})" in k if how else "(" not in k) for r in v]
        label = f"first subtask, {how}" if how else "later subtasks, from the step after the previous one counted"
        print(f"{label}: {sum(r[0] for r in rows)} of {len(rows)} completed")
    failed = np.array([r[3:5] for v in outcome.values() for r in v if not r[0]]).reshape(-1, 2)
    far = failed[:, 0] > 0.2
    print(f"failed attempts: {len(failed)}; the tool never within 20 cm of the subtask's handle in {int(far.sum())}; "
          f"in the other {int((~far).sum())}, closest approach median {np.median(failed[~far, 0]) * 100:.1f} cm "
          f"(the demonstrations': {np.median(failed[~far, 1]) * 100:.1f} cm)")
    near = np.array([r[5] for v in outcome.values() for r in v if not r[0] and r[3] <= 0.2]).reshape(-1, 3)
    if len(near):
        med, mean_abs = np.round(np.median(near, 0) * 100, 1), np.round(np.abs(near).mean(0) * 100, 1)
        print(f"near misses: the handle's position from the tool at the closest approach, less the demonstration's "
              f"(x, y, z), median {med} cm, mean abs {mean_abs} cm")


if __name__ == "__main__":
    main()
