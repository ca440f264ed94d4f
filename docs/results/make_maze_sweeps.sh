#!/bin/sh
# Regenerates docs/results/baselines_maze40_sweeps.md and its curves: the maze's threshold sweep
# (NBDI's labels at novelty percentiles 90, 95, 97, 99; the paper's Figure 9a) and SPiRL at its
# H = 10 and at 26, the paper's avg-fixed length on the maze (Figure 11), 3 seeds each at 100k env
# steps: configs/maze_baselines.yaml restricted to these 6 methods, NBDI and SPiRL run to the
# sweeps' 100k rather than the main comparisons' 300k. One run of the pipeline, on its own data,
# novelty module and skill models, so the page's comparisons share one set of upstream stages
# (~2.5 hours of this 2-core machine). SPiRL at 20 and 30 (in the full config) ran apart, on a fresh
# run folder: `nbdi pipeline configs/maze_baselines.yaml --set 'methods=[spirl-fixed-20,spirl-fixed-30]'`,
# then `SKIP_RUNS=1 sh docs/results/make_maze_sweeps.sh` added them to the record (~30 min).
# Resumable: rerun after a stop. Run from the repository root. The page's runs are kept in
# docs/results/baselines_maze40_sweeps_runs.json (evaluation rows, labels and skill-model figures):
# `SKIP_RUNS=1 sh docs/results/make_maze_sweeps.sh` remakes the page from it without the run folders.
set -eu
NBDI=${NBDI:-.venv/bin/nbdi}
PY=${PY:-.venv/bin/python}
K='{steps: 100000}'
[ "${SKIP_RUNS:-0}" = 1 ] || $NBDI pipeline configs/maze_baselines.yaml \
    --set 'methods=[nbdi,nbdi-p90,nbdi-p95,nbdi-p99,spirl,spirl-fixed-26]' \
    --set "rl_methods={nbdi: $K, nbdi-p90: $K, nbdi-p95: $K, nbdi-p99: $K, spirl: $K, spirl-fixed-26: $K}"
$PY docs/results/baselines.py runs/maze_baselines maze40 --comparisons threshold,fixed \
    --record docs/results/baselines_maze40_sweeps_runs.json > docs/results/baselines_maze40_sweeps.md
