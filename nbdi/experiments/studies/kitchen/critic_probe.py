"""Where a skill agent's critic climbs: its Q on stored skill transitions, by executed skill length.

For an `nbdi rl` run's checkpoint and a replay buffer of skill transitions (``replay_*.npz``, kept
by ``keep_replay`` or a run stopped mid-way), prints for each band of skill length k: how many
transitions, the critics' mean Q(s, z), the one-step target y = R + gamma^k (Qbar(s', z') - omega
D(s')) with z' from the policy, and y - Q (the push of one backup); then the chains of one-step
skills (transitions linked by s' = next s), and how often the skill model's termination head fires
on the first step of a skill drawn from the prior at the states where one-step skills began.

  python -m nbdi.experiments.studies.kitchen.critic_probe RUN SKILLS REPLAY

e.g. the NBDI seed-0 agent at 500k on the transitions of its first 50k steps:

  python -m nbdi.experiments.studies.kitchen.critic_probe runs/kitchen_500k/rl/nbdi_kitchenmkbl_v0_s0 \\
      runs/kitchen_500k/skills_nbdi runs/kitchen_ab/nbdi_compiled_fp32_s0/checkpoints/replay_50000.npz
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

BANDS = ((1, 1), (2, 5), (6, 10), (11, 20), (21, 29), (30, 30))


def one_step_chains(state: np.ndarray, next_state: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Lengths of the runs of consecutive one-step transitions (j follows i where state[j] is
    next_state[i], bit for bit)."""
    where = {row.tobytes(): j for j, row in enumerate(state)}
    nxt = np.array([where.get(row.tobytes(), -1) for row in next_state])
    has_prev = np.zeros(len(k), bool)
    has_prev[nxt[nxt >= 0]] = True
    prev_is_one = np.zeros(len(k), bool)
    linked = np.flatnonzero(nxt >= 0)
    prev_is_one[nxt[linked]] = k[linked] == 1
    runs = []
    for i in np.flatnonzero((k == 1) & ~prev_is_one):
        n, j = 0, i
        while j >= 0 and k[j] == 1:
            n, j = n + 1, nxt[j]
        runs.append(n)
    return np.asarray(runs, int)


def main(argv: list[str] | None = None) -> None:
    from ....checkpoints import load_checkpoint
    from ....nets import gaussian_kl
    from ....rl.executor import SkillExecutor
    from ....rl.networks import GaussianActor, TwinCritic
    from ....skills.train import LoadedSkills

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", help="an `nbdi rl` run folder (its checkpoints/last.pt)")
    ap.add_argument("skills", help="the skill run folder the agent used")
    ap.add_argument("replay", help="a replay_*.npz of skill transitions")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    sk = LoadedSkills.load(args.skills)
    ck = load_checkpoint(f"{args.run}/checkpoints/last.pt")
    sac = ck["sac"]
    data = np.load(args.replay)
    b = {key: torch.from_numpy(data[key]) for key in data.files if key != "capacity"}
    state_dim, nz = b["state"].shape[1], sk.latent_dim
    actor = GaussianActor.from_skill_prior(sk.model)
    actor.load_state_dict(sac["actor"])
    critic, target = TwinCritic(state_dim, nz, None), TwinCritic(state_dim, nz, None)
    critic.load_state_dict(sac["critic"])
    target.load_state_dict(sac["critic_target"])
    omega = float(sac["log_omega"].exp())
    gamma = 0.99 ** 0.1
    with torch.no_grad():
        q = critic(b["state"], None, b["action"]).mean(0)
        mu, ls = actor(b["next_state"])
        z_next = mu + ls.exp() * torch.randn_like(mu)
        d_next = gaussian_kl(mu, ls, b["next_prior_mu"], b["next_prior_logstd"])
        q_next = target(b["next_state"], None, z_next).min(0).values
        y = b["reward"] + gamma ** b["k"] * (1 - b["done"]) * (q_next - omega * d_next)
    k = b["k"].numpy().astype(int)
    print(f"{args.run} at {ck['env_steps']} env steps, on {len(k)} transitions of {args.replay}; omega {omega:.4f}")
    print("| skill length | transitions | Q(s, z) | target y | y - Q | gamma^k |")
    print("|---|---|---|---|---|---|")
    for lo, hi in BANDS:
        m = (k >= lo) & (k <= hi)
        if m.any():
            print(f"| {lo}-{hi} | {m.sum()} | {q[m].mean():.2f} | {y[m].mean():.2f} | {(y - q)[m].mean():+.2f} "
                  f"| {(gamma ** k[m]).mean():.4f} |")
    runs = one_step_chains(data["state"], data["next_state"], k)
    if len(runs):
        print(f"one-step skills: {(k == 1).sum()} in {len(runs)} chains; chain length mean {runs.mean():.1f}, "
              f"max {runs.max()}; {runs[runs >= 10].sum() / (k == 1).sum():.0%} of them in chains of 10 or more")
        executor = SkillExecutor(sk.model)
        m = k == 1
        mu_p, std_p = data["prior_mu"][m], np.exp(data["prior_logstd"][m])  # the prior stored with each
        rng = np.random.default_rng(0)
        fired = [executor((mu_p + std_p * rng.standard_normal(mu_p.shape)).astype(np.float32), data["state"][m],
                          None)[1] > 0.5 for _ in range(16)]
        fired = np.mean(fired, 0)
        print(f"where one-step skills began, the head fires on the first step for {fired.mean():.0%} of z ~ prior "
              f"(on {(fired > 0.9).mean():.0%} of those states for more than 90 % of z)")


if __name__ == "__main__":
    main()
