#!/bin/sh
# Regenerates the equal-update-budget check of docs/results/maze.md: NBDI on the 30x30 maze with
# 2 gradient updates per skill transition, so that it gets about as many SAC updates per env step
# as SPiRL (whose skills are 10 steps; NBDI's executed skills average ~20 there). Everything else
# as in configs/maze_results.yaml (its skills and the same agent config); needs that experiment's
# run folder (sh docs/results/make_maze_results.sh). About 30 minutes on 2 cores; resumable.
set -eu
NBDI=${NBDI:-.venv/bin/nbdi}
SRC=runs/maze_results
OUT=runs/maze_equal_updates
run() {
    $NBDI rl --env nbdi/Maze30-v0 --method nbdi --seed "$1" --skills $SRC/skills_nbdi \
        --config $SRC/configs/rl_nbdi_maze30_v0_s0.yaml --set updates_per_choice=2.0 \
        --out $OUT/nbdi_maze30_v0_s"$1" --resume > /dev/null
}
mkdir -p $OUT
run 0 & run 1; wait
run 2
$NBDI report $OUT/nbdi_maze30_v0_s0 $OUT/nbdi_maze30_v0_s1 $OUT/nbdi_maze30_v0_s2 --out $OUT/report
cat $OUT/report/results.md $OUT/report/skill_lengths.md
