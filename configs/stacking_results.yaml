# The block-stacking experiment: NBDI vs SPiRL vs flat SAC on the sparse 11-block task
# nbdi/StackingSparse-v0 (reward per step = the highest stack's height; metric: blocks stacked at
# the end, the episode score).
#   nbdi pipeline configs/stacking_results.yaml     (resumable: rerun the same command after a stop)
# Data: 1,000 scripted-expert episodes, one tower of 2-4 blocks each in a random 5-block scene
# (never the downstream row), with DART-style noise on the executed dy, dz (std 0.3; the data
# records the expert's own action): without it the skills cannot follow even their own
# demonstrations in closed loop (docs/stacking.md, "Closed loop"). Novelty: image + state ICM (stacking preset, forward width 70);
# decision points at the 97th percentile. Skills: NBDI H 30, SPiRL H 10, KL weight 1e-4 (the
# stacking preset), 10 epochs. Agents: 100k env steps each, 3 seeds, delta 1, each evaluation with
# the mean and the sampled policy on the same 8 episodes (the paper trains for millions of steps;
# the 32x32 views keep the agents on the reference update, 12-25 min per agent here, two side by
# side). keep_replay: a finished agent can go on (`nbdi rl --out RUN --resume --steps N`).
out: runs/stacking_results
collector: stacking
collect:
  episodes: 1000
  workers: 2
  action_noise: 0.3
novelty: {}                      # stacking preset (from the data's environment), early stopping
label_percentile: 97.0
skills:
  epochs: 10
  steps_per_epoch: 150
envs: [nbdi/StackingSparse-v0]   # 11 blocks in a row, 1,000 steps
rl:
  steps: 100000
  envs: 8
  learning_starts: 5000
  log_interval: 10000
  eval_interval: 25000
  eval_episodes: 8
  checkpoint_interval: 25000
  keep_replay: true
  eval_policy: both
rl_sac:
  updates_per_choice: 0.125      # one update per lock-step of the 8 environments
methods: [nbdi, spirl, sac]
seeds: [0, 1, 2]
# one skill fit shared by the seeds' agents (the records on the results pages were made so)
seed_scope: rl
parallel: 2
