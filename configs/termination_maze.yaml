# The termination study's maze data and skill model (docs/skills.md, "Which termination head"):
# the data, novelty module and labels of configs/maze_results.yaml, and NBDI's skill model with the
# default (separate) head at the results' budget, 10 x 150 steps. The study reads the fit's frozen
# features and trains each candidate head on them.
#   nbdi study termination --only maze
out: runs/termination/maze
collect:
  episodes: 200
novelty: {}
label_percentile: 97.0
skills:
  epochs: 10
  steps_per_epoch: 150
envs: [nbdi/Maze40-v0]
methods: [nbdi]
seeds: [0]
seed_scope: rl
parallel: 1
report: false
