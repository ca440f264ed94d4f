#!/bin/sh
# Regenerates docs/figures/grid_*.png and the numbers in docs/grid-study.md (run from the repo root).
set -eu
NBDI=${NBDI:-.venv/bin/nbdi}
$NBDI grid-study --out runs/grid8 --overwrite                                   # Figure 3 set-up
$NBDI grid-study --layout grid21 --trajectories 100 --out runs/grid21_100 --overwrite
$NBDI grid-study --layout grid21 --trajectories 10000 --out runs/grid21_10000 --overwrite
$NBDI grid-compare runs/grid21_100 runs/grid21_10000
cp runs/grid8/plots/figure3.png docs/figures/grid8_figure3.png
cp runs/grid8/plots/baselines.png docs/figures/grid8_baselines.png
cp runs/grid21_100/plots/figure3.png docs/figures/grid21_100_figure3.png
cp runs/grid21_100/plots/baselines.png docs/figures/grid21_100_baselines.png
cp runs/grid21_10000/plots/figure3.png docs/figures/grid21_10000_figure3.png
cp runs/grid21_10000/plots/baselines.png docs/figures/grid21_10000_baselines.png
