#!/bin/sh
# Regenerates docs/results/kitchen*: the kitchen experiment (configs/kitchen_results.yaml: 600
# expert episodes, NBDI vs SPiRL vs flat SAC on nbdi/KitchenMKBL-v0, 200k env steps per skill
# agent, 150k for flat SAC, 3 seeds), the priors' closed-loop probes and the kitchen pictures.
# Run from the repository root; about 2 hours on 2 cores.
set -eu
NBDI=${NBDI:-.venv/bin/nbdi}
OUT=runs/kitchen_results
$NBDI pipeline configs/kitchen_results.yaml
for m in nbdi spirl; do  # each prior alone in closed loop, sampled z and mean z, 64 episodes
    for z in sample mean; do
        [ -f $OUT/probe_${m}_$z/probe.json ] || $NBDI --threads 1 skills probe --skills $OUT/skills_$m \
            --env nbdi/KitchenMKBL-v0 --episodes 64 --z $z --out $OUT/probe_${m}_$z > /dev/null
    done
done
python docs/results/kitchen_probes.py $OUT > docs/results/kitchen_probes.md
python docs/results/kitchen_diagnostics.py $OUT/rl > docs/results/kitchen_diagnostics.md
$NBDI kitchen timeline --data $OUT/data.h5 --labels $OUT/novelty/labels.h5 \
    --out docs/figures/kitchen_timeline.png --episodes 4
$NBDI kitchen filmstrip --out docs/figures/kitchen_filmstrip.png
cp $OUT/report/results.md docs/results/kitchen_results.md
cp $OUT/report/skill_lengths.md docs/results/kitchen_skill_lengths.md
cp $OUT/report/results.json docs/results/kitchen_results.json
for f in $OUT/report/curves_*.png; do cp "$f" docs/results/$(basename "$f"); done
