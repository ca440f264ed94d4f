#!/bin/sh
# Extends the SPiRL and NBDI runs of docs/results/maze.md on one maze (MAZE=40, the default, or
# MAZE=30) from 100k to 300k env steps: each resumes from its 100k checkpoint (copied to
# runs/maze_longer/rl/, or runs/maze30_longer/rl/), 2 runs at a time; then the report and 40
# sampled episodes of each final policy. THREADS=N runs each on N torch threads. Needs
# runs/maze_results (make_maze_results.sh). About 60-75 minutes on 2 cores; rerun it to resume
# after an interruption.
set -eu
NBDI=${NBDI:-.venv/bin/nbdi}
STEPS=${STEPS:-300000}
MAZE=${MAZE:-40}
case "$MAZE" in
    40) NAME=maze_longer ;;
    30) NAME=maze30_longer ;;
    *) echo "MAZE must be 40 or 30, got $MAZE" >&2; exit 2 ;;
esac
OUT=runs/$NAME
THREADS_ARG=${THREADS:+--threads $THREADS}
export NBDI STEPS MAZE OUT THREADS_ARG
mkdir -p "$OUT/rl" "$OUT/logs"
for m in spirl nbdi; do for s in 0 1 2; do echo "$m $s"; done; done | xargs -P 2 -L 1 sh -c '
    src=runs/maze_results/rl/$0_maze${MAZE}_v0_s$1; dst=$OUT/rl/$0_maze${MAZE}_v0_s$1
    [ -d "$dst" ] || cp -r "$src" "$dst"
    $NBDI $THREADS_ARG rl --env "nbdi/Maze${MAZE}-v0" --method "$0" --seed "$1" --skills "runs/maze_results/skills_$0" \
        --config "$dst/config.yaml" --steps "$STEPS" --out "$dst" --resume > "$OUT/logs/$0_s$1.log" 2>&1'
$NBDI report "$OUT"/rl/* --out "$OUT/report"
$NBDI behaviour "$OUT"/rl/* --episodes 40 --envs 8 --out "$OUT/behaviour_sampled"
cp "$OUT/report/results.md" "docs/results/${NAME}_results.md"
cp "$OUT/report/skill_lengths.md" "docs/results/${NAME}_skill_lengths.md"
cp "$OUT/report/results.json" "docs/results/${NAME}_results.json"
for f in "$OUT"/report/curves_*.png; do cp "$f" "docs/results/longer_$(basename "$f")"; done
