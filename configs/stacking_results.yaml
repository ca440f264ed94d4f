# The block-stacking experiment: NBDI vs SPiRL vs flat SAC on the sparse 11-block task
# nbdi/StackingSparse-v0 (reward per step = the highest stack's height; metric: blocks stacked at
# the end, the episode score).
#   nbdi pipeline configs/stacking_results.yaml     (resumable: rerun the same command after a stop)
# Data: 1,000 scripted-expert episodes, one tower of 2-4 blocks each in a random 5-block scene
# (never the downstream row). Novelty: image + state ICM (stacking preset, forward width 70);
# decision points at the 97th percentile. Skills: NBDI H 30, SPiRL H 10, KL weight 1e-4 (the
# stacking preset), 10 epochs. Agents: 200k env steps each (the paper trains for millions; 200k fits a 2-core
# machine in about 2 hours for the nine agents), 3 seeds,
# delta 1, each evaluation with the mean and the sampled policy on the same 8 episodes.
out: runs/stacking_results
collector: stacking
collect:
  episodes: 1000
  workers: 2
novelty: {}                      # stacking preset (from the data's environment), early stopping
label_percentile: 97.0
skills:
  epochs: 10
  steps_per_epoch: 150
envs: [nbdi/StackingSparse-v0]   # 11 blocks in a row, 1,000 steps
rl:
  steps: 200000
  envs: 8
  learning_starts: 5000
  log_interval: 10000
  eval_interval: 25000
  eval_episodes: 8
  checkpoint_interval: 50000
  eval_policy: both
rl_sac:
  updates_per_choice: 0.125      # one update per lock-step of the 8 environments
methods: [nbdi, spirl, sac]
seeds: [0, 1, 2]
parallel: 2
