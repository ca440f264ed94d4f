# The termination study's kitchen data and skill model (docs/skills_termination.md): the data,
# novelty module and labels of configs/kitchen_results.yaml (600 clean expert episodes), and
# NBDI's skill model with the default head (its own phase after the epochs) at the results'
# budget, 10 passes.
#   nbdi study termination --only kitchen
out: runs/termination/kitchen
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
methods: [nbdi]
seeds: [0]
seed_scope: rl
parallel: 1
report: false
