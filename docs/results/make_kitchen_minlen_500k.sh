#!/bin/sh
# Regenerates docs/results/kitchen_minlen_500k.md and the 500k_m5_curves_*.png: NBDI with
# min_skill_length 5 continued from its 200k runs (runs/kitchen_minlen, make_kitchen_minlen.sh) to
# 500k env steps (evaluations every 50k, as configs/kitchen_500k.yaml), 3 seeds, against the 500k
# NBDI, SPiRL and SAC runs of runs/kitchen_500k (make_kitchen_500k.sh). Run from the repository
# root; about 1 hour with the three runs side by side (--threads 1 each); rerun to resume.
set -eu
NBDI=${NBDI:-.venv/bin/nbdi}
OUT=runs/kitchen_minlen_500k
mkdir -p $OUT
for s in 0 1 2; do
    run=$OUT/nbdi_m5_s$s
    [ -d $run ] || cp -r runs/kitchen_minlen/nbdi_m5_s$s $run
    $NBDI --threads 1 rl --out $run --resume --steps 500000 --set eval_interval=50000 \
        --set checkpoint_interval=50000 > $run/resume500k.log 2>&1 &
done
wait
.venv/bin/python docs/results/kitchen_minlen.py "NBDI=runs/kitchen_500k/rl/nbdi_*" \
    "NBDI, min_skill_length 5=$OUT/nbdi_m5_s*" "SPiRL=runs/kitchen_500k/rl/spirl_*" > docs/results/kitchen_minlen_500k.md
.venv/bin/python - <<'PY'
import glob
from nbdi.experiments.report import write_report
runs = sorted(glob.glob("runs/kitchen_500k/rl/*")) + sorted(glob.glob("runs/kitchen_minlen_500k/nbdi_m5_s[0-9]"))
group_of = {r: "NBDI, min_skill_length 5" for r in runs if "nbdi_m5" in r}
write_report(runs, "runs/kitchen_minlen_500k/report", group_of)
PY
cp $OUT/report/results.md docs/results/kitchen_minlen_500k_results.md
for f in $OUT/report/curves_*.png; do cp "$f" "docs/results/500k_m5_$(basename "$f")"; done
