#!/bin/sh
# Regenerates docs/figures/maze*.png (run from the repo root; about 20 s).
set -eu
NBDI=${NBDI:-.venv/bin/nbdi}
$NBDI maze render --maze maze30 --out docs/figures/maze30.png
$NBDI maze render --maze maze40 --out docs/figures/maze40.png
$NBDI collect maze --episodes 20 --seed 0 --out runs/maze_figure_data.h5 --force
SEED=$(.venv/bin/python -c "from nbdi.data import load_dataset; print(load_dataset('runs/maze_figure_data.h5').metadata[0]['layout_seed'])")
$NBDI maze render --maze "train:$SEED" --data runs/maze_figure_data.h5 --out docs/figures/maze_train_example.png
