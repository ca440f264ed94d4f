# The kitchen experiment at the paper's scale of comparison: NBDI vs SPiRL vs flat SAC on the ordered
# kitchen task nbdi/KitchenMKBL-v0 (microwave -> kettle -> bottom burner -> light switch).
#   nbdi pipeline configs/kitchen_500k.yaml      (resumable: rerun the same command after a stop)
# Data: 600 scripted-expert episodes of 3-4 subtasks in varied orders, never the downstream order,
# the clean expert (noise injection did not help the priors at 200 episodes: docs/skills.md).
# Skills: NBDI with its separate termination head (H 30), SPiRL (H 10), 10 epochs each.
# Agents: 500k env steps for the skill agents, 200k for flat SAC (it learns nothing at 100k), 3
# seeds, delta 5, each evaluation with the mean and the sampled policy on the same 8 episodes.
# About 3 hours on 2 cores (two stages at a time): data and skills ~35 min, each pair of skill agents
# ~30 min (the kitchen steps at ~470 env steps/s per process), the three flat SAC runs ~30 min.
out: runs/kitchen_500k
collector: kitchen
collect:
  episodes: 600
  workers: 2
novelty: {}                      # kitchen preset (30-d state), early stopping
label_percentile: 97.0
skills:
  epochs: 10                     # alpha 5e-4 (kitchen preset); H = 30 (nbdi), 10 (spirl)
envs: [nbdi/KitchenMKBL-v0]      # 280 steps, +1 per subtask in order
rl:
  steps: 500000
  envs: 8
  learning_starts: 5000
  log_interval: 10000
  eval_interval: 25000
  eval_episodes: 8
  checkpoint_interval: 25000
  eval_policy: both
rl_nbdi:
  sac: {target_divergence: 5.0}  # delta for the kitchen (SPEC)
rl_spirl:
  sac: {target_divergence: 5.0}
rl_sac:
  steps: 200000
  updates_per_choice: 0.125      # one update per lock-step of the 8 environments
methods: [nbdi, spirl, sac]
seeds: [0, 1, 2]
parallel: 2
