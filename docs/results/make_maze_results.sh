#!/bin/sh
# Regenerates docs/results/maze*: the maze experiment (configs/maze_results.yaml: 40x40, 3 seeds;
# then 30x30, 3 seeds) and the paper's Figure 5 pictures. Run from the repository root; about
# 2 hours on 2 cores.
set -eu
NBDI=${NBDI:-.venv/bin/nbdi}
$NBDI pipeline configs/maze_results.yaml
# the 30x30 maze, 3 seeds, with the same data, novelty and skills (reused)
$NBDI pipeline configs/maze_results.yaml --set 'envs=[nbdi/Maze30-v0]'
$NBDI behaviour runs/maze_results/rl/spirl_maze40_v0_s0 runs/maze_results/rl/nbdi_maze40_v0_s0 \
    --episodes 100 --out runs/maze_results/behaviour
cp runs/maze_results/report/results.md docs/results/maze_results.md
cp runs/maze_results/report/skill_lengths.md docs/results/maze_skill_lengths.md
cp runs/maze_results/report/results.json docs/results/maze_results.json
for f in runs/maze_results/report/curves_*.png; do cp "$f" docs/results/$(basename "$f"); done
cp runs/maze_results/behaviour/behaviour.png docs/results/maze40_behaviour.png
