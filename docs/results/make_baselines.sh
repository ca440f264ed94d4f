#!/bin/sh
# Regenerates docs/results/baselines_maze40.md (the main comparisons), baselines_maze40_sweeps.md
# (threshold and fixed lengths), baselines_maze40_run_time_novelty.md,
# baselines_maze40_zero_shot.md, baselines_maze40_progress.md, baselines_maze40_behaviour.png,
# baselines_kitchenmkbl.md and the baselines_*.png curves (docs/results/baselines.md reads them):
# every baseline and ablation of the method registry on the 40x40 maze (configs/maze_baselines.yaml:
# 17 methods x 3 seeds, ~14 hours of this 2-core machine) and the paper's kitchen subset
# (configs/kitchen_baselines.yaml, reusing the stages of docs/results/kitchen.md: ~14 more agents x 3
# seeds). Run from the repository root; both pipelines resume where they stopped (rerun this
# script); the tables cover the runs finished so far. SKIP_RUNS=1 remakes the pages that have a
# record of their runs (sweeps, main maze comparisons, kitchen) from it, and nothing else.
set -eu
NBDI=${NBDI:-.venv/bin/nbdi}
PY=${PY:-.venv/bin/python}
[ "${SKIP_RUNS:-0}" = 1 ] || $NBDI pipeline configs/maze_baselines.yaml
$PY docs/results/baselines.py runs/maze_baselines maze40 --comparisons threshold,fixed \
    --record docs/results/baselines_maze40_sweeps_runs.json > docs/results/baselines_maze40_sweeps.md
# the main page is kept with a record of its runs, as make_slice.sh maze (the grid in parts) keeps it;
# with SKIP_RUNS=1 it is remade only from an existing record
if [ "${SKIP_RUNS:-0}" != 1 ] || [ -f docs/results/baselines_maze40_runs.json ]; then
    $PY docs/results/baselines.py runs/maze_baselines maze40 --comparisons flat,criteria,variable,ablations \
        --record docs/results/baselines_maze40_runs.json > docs/results/baselines_maze40.md
fi
# the policy readings have no record: they read the run folders, so only after the whole grid has run
if [ "${SKIP_RUNS:-0}" != 1 ]; then
    $PY docs/results/maze_run_time_novelty.py runs/maze_baselines nbdi/Maze40-v0 8 \
        > docs/results/baselines_maze40_run_time_novelty.md
    $PY docs/results/maze_zero_shot.py configs/maze_baselines.yaml 32 > docs/results/baselines_maze40_zero_shot.md
    $PY docs/results/maze_progress.py runs/maze_baselines 32 > docs/results/baselines_maze40_progress.md
    R=runs/maze_baselines/rl
    $NBDI --threads 1 behaviour $R/sac_maze40_v0_s0 $R/sac-novelty_maze40_v0_s0 $R/bc-sac_maze40_v0_s0 \
        $R/nbdi_maze40_v0_s0 --episodes 16 --envs 8 --out runs/maze_baselines_behaviour
    cp runs/maze_baselines_behaviour/behaviour.png docs/results/baselines_maze40_behaviour.png
fi
[ "${SKIP_RUNS:-0}" = 1 ] || $NBDI pipeline configs/kitchen_baselines.yaml
# the kitchen page is kept with a record of its runs, as make_slice.sh kitchen (the grid in parts) keeps it
if [ -d runs/kitchen_results/rl ] || [ -f docs/results/baselines_kitchenmkbl_runs.json ]; then
    $PY docs/results/baselines.py runs/kitchen_results kitchenmkbl \
        --record docs/results/baselines_kitchenmkbl_runs.json > docs/results/baselines_kitchenmkbl.md
fi
