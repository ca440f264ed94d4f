# The kitchen experiment at 500k env steps per skill agent (docs/results/kitchen/kitchen.md, "500k"):
# configs/kitchen_results.yaml with rl.steps 500000 (evaluations and checkpoints every 50k), flat
# SAC as there (150k). Resumable: rerun the same command after a stop.
#   nbdi pipeline configs/kitchen_500k.yaml
# Its first 200k steps are, digit for digit, the 200k runs of configs/kitchen_results.yaml
# (evaluations and checkpoints do not change training), so a 200k run folder with its replay
# buffer can be copied in and resumed from there; a resume restarts the episodes in flight at the
# checkpoint (README), so the steps after it are another draw of the same process.
out: runs/kitchen_500k
collector: kitchen
collect:
  episodes: 600
  workers: 2
  action_noise: [0.0, 0.0]
  start_posture: 0.0
novelty: {}
label_percentile: 97.0
skills:
  epochs: 10
envs: [nbdi/KitchenMKBL-v0]
rl:
  steps: 500000
  envs: 8
  learning_starts: 5000
  log_interval: 10000
  eval_interval: 50000
  eval_episodes: 8
  checkpoint_interval: 50000
  eval_policy: both
rl_nbdi:
  sac: {target_divergence: 5.0}
rl_spirl:
  sac: {target_divergence: 5.0}
rl_sac:
  steps: 150000
  updates_per_choice: 0.125
  eval_interval: 25000
  checkpoint_interval: 25000
methods: [nbdi, spirl, sac]
seeds: [0, 1, 2]
# one skill fit shared by the seeds' agents (the records on the results pages were made so)
seed_scope: rl
parallel: 2
