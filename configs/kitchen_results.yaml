# The kitchen experiment of docs/results/kitchen/kitchen.md: NBDI vs SPiRL vs flat SAC on the ordered
# kitchen task nbdi/KitchenMKBL-v0 (microwave -> kettle -> bottom burner -> light switch).
#   nbdi pipeline configs/kitchen_results.yaml      (resumable: rerun the same command after a stop)
# Data: 600 scripted-expert episodes of 3-4 subtasks in varied orders, never the downstream order,
# the clean expert (noise injection did not help the priors at 200 episodes: docs/skills.md).
# Skills: NBDI with its separate termination head (H 30, the default), SPiRL (H 10), 10 epochs each.
# Agents: 200k env steps for the skill agents, 150k for flat SAC, 3 seeds, delta 5, each evaluation
# with the mean and the sampled policy on the same 8 episodes. A budget that fits a 2-core CPU:
# about 2 hours with two stages at a time (data ~40 min, novelty and skills ~15 min, each pair of
# agents ~15-25 min at ~400 kitchen env steps/s per process).
out: runs/kitchen_results
collector: kitchen
collect:
  episodes: 600
  workers: 2
  action_noise: [0.0, 0.0]       # the clean expert (the collector's default too), pinned
  start_posture: 0.0
novelty: {}                      # kitchen preset (30-d state), early stopping
label_percentile: 97.0
skills:
  epochs: 10                     # alpha 5e-4 (kitchen preset); H = 30 (nbdi), 10 (spirl)
envs: [nbdi/KitchenMKBL-v0]      # 280 steps, +1 per subtask in order
rl:
  steps: 200000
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
  steps: 150000
  updates_per_choice: 0.125      # one update per lock-step of the 8 environments
methods: [nbdi, spirl, sac]
seeds: [0, 1, 2]
# one skill fit shared by the seeds' agents (the records on the results pages were made so)
seed_scope: rl
parallel: 2
