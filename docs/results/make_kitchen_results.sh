#!/bin/sh
# Regenerates docs/results/kitchen*: the kitchen experiment (configs/kitchen_results.yaml: 600
# expert episodes, NBDI vs SPiRL vs flat SAC on nbdi/KitchenMKBL-v0, 100k env steps per agent,
# 3 seeds) and the kitchen pictures. Run from the repository root; about 1.5 hours on 2 cores.
set -eu
NBDI=${NBDI:-.venv/bin/nbdi}
$NBDI pipeline configs/kitchen_results.yaml
$NBDI kitchen timeline --data runs/kitchen_results/data.h5 --labels runs/kitchen_results/novelty/labels.h5 \
    --out docs/figures/kitchen_timeline.png --episodes 4
$NBDI kitchen filmstrip --out docs/figures/kitchen_filmstrip.png
cp runs/kitchen_results/report/results.md docs/results/kitchen_results.md
cp runs/kitchen_results/report/skill_lengths.md docs/results/kitchen_skill_lengths.md
cp runs/kitchen_results/report/results.json docs/results/kitchen_results.json
for f in runs/kitchen_results/report/curves_*.png; do cp "$f" docs/results/$(basename "$f"); done
