#!/bin/sh
# Regenerates docs/figures/novelty_*.png and the numbers in docs/novelty.md (run from the repo
# root; about 20 minutes on 2 cores: two ICM fits of up to 20,000 steps).
set -eu
NBDI=${NBDI:-.venv/bin/nbdi}
SPIRL=${SPIRL:-../shared/data/spirl_maze_sample}
$NBDI novelty fit --data "$SPIRL" --out runs/novelty_spirl --overwrite
$NBDI novelty label --model runs/novelty_spirl --data "$SPIRL" --json
$NBDI novelty show --model runs/novelty_spirl --data "$SPIRL" --out runs/novelty_spirl/show
for f in extremes trajectories positions; do cp runs/novelty_spirl/show/$f.png docs/figures/novelty_spirl_$f.png; done
$NBDI collect maze --episodes 200 --out runs/maze200.h5 --force --json
$NBDI novelty fit --data runs/maze200.h5 --out runs/novelty_maze200 --overwrite
$NBDI novelty label --model runs/novelty_maze200 --data runs/maze200.h5 --json
$NBDI novelty show --model runs/novelty_maze200 --data runs/maze200.h5 --out runs/novelty_maze200/show
for f in extremes positions maze_cells; do cp runs/novelty_maze200/show/$f.png docs/figures/novelty_maze200_$f.png; done
