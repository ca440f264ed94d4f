#!/bin/sh
# Runs part of a baselines grid and adds its runs to the grid's record, from which its page is made:
#   maze     configs/maze_baselines.yaml's main comparisons (flat baselines, terminating criteria,
#            other variable-length methods, NoTermDistr and cumulative sum; ~12 hours in all here)
#            -> docs/results/baselines_maze40_runs.json -> docs/results/baselines_maze40.md
#   kitchen  configs/kitchen_baselines.yaml (~13 methods x 3 seeds at ~20 min each after ~30 min of
#            shared stages) -> docs/results/baselines_kitchenmkbl_runs.json -> baselines_kitchenmkbl.md
# A whole grid is more than one sitting of this 2-core machine, and run folders are not kept in git.
# Each part runs the shared stages it needs (data, novelty module, the named methods' labels, skill
# models and offline policies: reused while the run folder is kept; where they are rerun,
# baselines.py warns if their thresholds or skill-model losses differ from the recorded ones, keeps
# the recorded fits in the tables while recorded runs were made on them, and lists on the page the
# runs made on the other fit) and the named methods' agents, 3 seeds each:
#   sh docs/results/make_slice.sh kitchen nbdi spirl sac     # kitchen.md's three (~1.6 hours from nothing)
#   sh docs/results/make_slice.sh kitchen spirl-fixed-25     # one more method (~40 min: its skills, 3 agents)
#   sh docs/results/make_slice.sh maze nbdi spirl            # NBDI and SPiRL at 300k
#   SKIP_RUNS=1 sh docs/results/make_slice.sh kitchen        # the page from the record alone
# Resumable: rerun the same command after a stop. Run from the repository root. On the maze the
# sweeps (make_maze_sweeps.sh) share the run folder: their NBDI and SPiRL runs stop at 100k, and a
# part naming nbdi or spirl redoes them at the main comparisons' 300k (the sweeps' page keeps its
# 100k runs in its own record, and reads a longer run cut at 100k).
set -eu
NBDI=${NBDI:-.venv/bin/nbdi}
PY=${PY:-.venv/bin/python}
case "${1:-}" in
    maze) CONFIG=configs/maze_baselines.yaml ROOT=runs/maze_baselines SLUG=maze40
          COMPARISONS=flat,criteria,variable,ablations ;;
    kitchen) CONFIG=configs/kitchen_baselines.yaml ROOT=runs/kitchen_results SLUG=kitchenmkbl
             COMPARISONS= ;;  # every comparison: the kitchen's page has the sweeps too
    *) echo "usage: $0 maze|kitchen METHOD [METHOD ...] (names of the grid config's methods)" >&2; exit 2 ;;
esac
shift
RECORD=docs/results/baselines_${SLUG}_runs.json
if [ "${SKIP_RUNS:-0}" != 1 ]; then
    [ $# -gt 0 ] || { echo "$0: name the methods to run (names of $CONFIG's methods)" >&2; exit 2; }
    METHODS=$(echo "$*" | tr ' ' ',')
    $NBDI pipeline "$CONFIG" --set "methods=[$METHODS]"
elif [ ! -f "$RECORD" ]; then
    echo "$0: no $RECORD yet: run a part first" >&2; exit 2
fi
$PY docs/results/baselines.py "$ROOT" "$SLUG" ${COMPARISONS:+--comparisons "$COMPARISONS"} \
    --record "$RECORD" > "docs/results/baselines_$SLUG.md"
