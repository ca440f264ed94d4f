#!/bin/sh
# Runs part of the kitchen grid (configs/kitchen_baselines.yaml) and adds its runs to
# docs/results/baselines_kitchenmkbl_runs.json, from which docs/results/baselines_kitchenmkbl.md is
# made: the grid is ~13 agents x 3 seeds at ~25 min each after ~1 hour of shared stages (data,
# novelty module, skill models), more than one sitting of this 2-core machine, and run folders
# are not kept in git. Each slice reruns the shared stages it needs (they reproduce exactly on one
# machine type: baselines.py warns when a slice's thresholds or skill-model losses differ from the
# recorded ones) and the agents of the methods named, 3 seeds each:
#   sh docs/results/make_kitchen_slice.sh nbdi spirl sac           # kitchen.md's three (~2 hours)
#   sh docs/results/make_kitchen_slice.sh nbdi-p90 nbdi-p99        # two more methods (~2 hours)
#   SKIP_RUNS=1 sh docs/results/make_kitchen_slice.sh              # the page from the record alone
# Resumable: rerun the same command after a stop. Run from the repository root.
set -eu
NBDI=${NBDI:-.venv/bin/nbdi}
PY=${PY:-.venv/bin/python}
if [ "${SKIP_RUNS:-0}" != 1 ]; then
    [ $# -gt 0 ] || { echo "usage: $0 METHOD [METHOD ...] (names of configs/kitchen_baselines.yaml's methods)" >&2; exit 2; }
    METHODS=$(echo "$*" | tr ' ' ',')
    $NBDI pipeline configs/kitchen_baselines.yaml --set "methods=[$METHODS]"
fi
$PY docs/results/baselines.py runs/kitchen_results kitchenmkbl \
    --record docs/results/baselines_kitchenmkbl_runs.json > docs/results/baselines_kitchenmkbl.md
