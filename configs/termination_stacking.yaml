# The termination study's stacking data and skill model (docs/skills_termination.md): the data,
# novelty module and labels of configs/stacking_results.yaml, and NBDI's skill model with the
# default head (its own phase after the epochs) at the results' budget, 10 x 150 steps.
#   nbdi study termination --only stacking
out: runs/termination/stacking
collector: stacking
collect:
  episodes: 1000
  workers: 2
  action_noise: 0.3
novelty: {}
label_percentile: 97.0
skills:
  epochs: 10
  steps_per_epoch: 150
envs: [nbdi/StackingSparse-v0]
methods: [nbdi]
seeds: [0]
seed_scope: rl
parallel: 1
report: false
