#!/bin/sh
# Regenerates docs/results/stacking*: the block-stacking experiment (configs/stacking_results.yaml:
# 1,000 expert episodes with action noise 0.3, NBDI vs SPiRL vs flat SAC on nbdi/StackingSparse-v0, 100k env steps per
# agent, 3 seeds), the priors' closed-loop probes and the decision-point picture.
# Run from the repository root; resumable (rerun after a stop). About 7 hours on 2 cores.
set -eu
NBDI=${NBDI:-.venv/bin/nbdi}
OUT=runs/stacking_results
$NBDI pipeline configs/stacking_results.yaml
for m in nbdi spirl; do  # each prior alone in closed loop, sampled z and mean z, 64 episodes
    for z in sample mean; do
        [ -f $OUT/probe_${m}_$z/probe.json ] || $NBDI --threads 1 skills probe --skills $OUT/skills_$m \
            --env nbdi/StackingSparse-v0 --episodes 64 --z $z --out $OUT/probe_${m}_$z > /dev/null
    done
done
$NBDI stacking decisions --data $OUT/data.h5 --labels $OUT/novelty/labels.h5 \
    --out docs/figures/stacking_decisions_noise.png --json > $OUT/decisions.json
cp $OUT/report/results.md docs/results/stacking_results.md
cp $OUT/report/skill_lengths.md docs/results/stacking_skill_lengths.md
cp $OUT/report/results.json docs/results/stacking_results.json
for f in $OUT/report/curves_*.png; do cp "$f" docs/results/$(basename "$f"); done
