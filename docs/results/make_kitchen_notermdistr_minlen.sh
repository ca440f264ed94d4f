#!/bin/sh
# Regenerates docs/results/kitchen_notermdistr_minlen.md: the kitchen's NBDI-NoTermDistr agents with
# the run-time novelty rule held back for a skill's first 5 steps (`min_skill_length=5`), and NBDI's
# with its termination head held back as long, 3 seeds each at the 200k budget of
# configs/kitchen_baselines.yaml (the grid's skill models, configs and seeds), beside the grid's
# NoTermDistr, NBDI and SPiRL-10 runs, 95 % intervals. Needs runs/kitchen_results with those runs
# (make_slice.sh kitchen nbdi-notermdistr nbdi spirl). Run from the repository root; 15-18 min per
# agent here, rerun to resume. Agents can be named (`sh docs/results/make_kitchen_notermdistr_minlen.sh
# nbdi-notermdistr:1 nbdi:0`, one process each, two at a time on two cores); the page is written
# once all six have finished.
set -eu
NBDI=${NBDI:-.venv/bin/nbdi}
PY=${PY:-.venv/bin/python}
ROOT=runs/kitchen_results
OUT=runs/kitchen_notermdistr_minlen
ALL="nbdi-notermdistr:0 nbdi-notermdistr:1 nbdi-notermdistr:2 nbdi:0 nbdi:1 nbdi:2"
mkdir -p $OUT
for agent in ${*:-$ALL}; do
    method=${agent%:*} s=${agent#*:}
    case $method in
        nbdi-notermdistr) skills="$ROOT/skills_spirl_h30 --novelty $ROOT/novelty --labels $ROOT/novelty/labels.h5" ;;
        nbdi) skills=$ROOT/skills_nbdi ;;
        *) echo "$0: $method: not one of nbdi-notermdistr, nbdi" >&2; exit 2 ;;
    esac
    run=$OUT/${method}_m5_s$s
    if [ -f $run/config.yaml ]; then resume=--resume; else resume=; fi
    $NBDI --threads 1 rl --env nbdi/KitchenMKBL-v0 --method $method --seed $s --skills $skills \
        --config $ROOT/configs/rl_${method}_kitchenmkbl_v0_s$s.yaml --set min_skill_length=5 \
        --out $run $resume > $OUT/${method}_m5_s$s.log 2>&1
done
for agent in $ALL; do
    run=$OUT/${agent%:*}_m5_s${agent#*:}
    [ "$(tail -n 1 $run/metrics.csv 2>/dev/null | cut -d, -f1)" = 200000 ] || exit 0
done
{ echo "## NoTermDistr and NBDI on the kitchen, the skill end held back for 5 steps"
  echo
  echo "\`sh docs/results/make_kitchen_notermdistr_minlen.sh\`: 3 seeds per method at 200k env steps on"
  echo "nbdi/KitchenMKBL-v0 (runs/kitchen_results' skill models and configs plus \`min_skill_length=5\`),"
  echo "mean +- 95 % CI over the seeds, return = subtasks solved of 4. Readings: docs/results/baselines.md,"
  echo "\"The kitchen's NoTermDistr\"."
  echo
  $PY docs/results/kitchen_minlen.py --ci "NoTermDistr=$ROOT/rl/nbdi-notermdistr_*" \
    "NoTermDistr, min_skill_length 5=$OUT/nbdi-notermdistr_m5_s*" "NBDI=$ROOT/rl/nbdi_kitchenmkbl_v0_s*" \
    "NBDI, min_skill_length 5=$OUT/nbdi_m5_s*" "SPiRL (H = 10)=$ROOT/rl/spirl_kitchenmkbl_v0_s*" \
; } > docs/results/kitchen_notermdistr_minlen.md.tmp
mv docs/results/kitchen_notermdistr_minlen.md.tmp docs/results/kitchen_notermdistr_minlen.md
