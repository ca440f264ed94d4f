#!/bin/sh
# Extends the 30x30 SPiRL and NBDI runs of docs/results/maze.md from 100k to 300k env steps, as
# make_maze_longer.sh did for the 40x40 maze: each resumes from its 100k checkpoint (copied to
# runs/maze30_longer/rl/), 2 runs at a time on one torch thread each; then the report and 40
# sampled episodes of each final policy. Needs runs/maze_results (make_maze_results.sh). About
# 70 minutes on 2 cores; rerun it to resume after an interruption.
set -eu
NBDI=${NBDI:-.venv/bin/nbdi}
STEPS=${STEPS:-300000}
export NBDI STEPS
mkdir -p runs/maze30_longer/rl runs/maze30_longer/logs
for m in spirl nbdi; do for s in 0 1 2; do echo "$m $s"; done; done | xargs -P 2 -L 1 sh -c '
    src=runs/maze_results/rl/$0_maze30_v0_s$1; dst=runs/maze30_longer/rl/$0_maze30_v0_s$1
    [ -d "$dst" ] || cp -r "$src" "$dst"
    $NBDI --threads 1 rl --env nbdi/Maze30-v0 --method "$0" --seed "$1" --skills "runs/maze_results/skills_$0" \
        --config "$dst/config.yaml" --steps "$STEPS" --out "$dst" --resume > "runs/maze30_longer/logs/$0_s$1.log" 2>&1'
$NBDI report runs/maze30_longer/rl/* --out runs/maze30_longer/report
$NBDI behaviour runs/maze30_longer/rl/* --episodes 40 --envs 8 --out runs/maze30_longer/behaviour_sampled
cp runs/maze30_longer/report/results.md docs/results/maze30_longer_results.md
cp runs/maze30_longer/report/skill_lengths.md docs/results/maze30_longer_skill_lengths.md
cp runs/maze30_longer/report/results.json docs/results/maze30_longer_results.json
for f in runs/maze30_longer/report/curves_*.png; do cp "$f" "docs/results/longer_$(basename "$f")"; done
