#!/bin/sh
# Two more seeds (3 and 4) of the 40x40 SPiRL and NBDI agents at 300k env steps, with the settings
# of the runs in runs/maze_longer/ (the seed-0 run's config.yaml; same skills), so that the 300k
# comparison of docs/results/maze.md has 5 seeds per method. Then the report and 40 sampled
# episodes of each final policy over all 5 seeds. Needs make_maze_longer.sh first. About 50
# minutes on 2 cores (2 runs at a time, one torch thread each); rerun it to resume.
set -eu
NBDI=${NBDI:-.venv/bin/nbdi}
STEPS=${STEPS:-300000}
export NBDI STEPS
mkdir -p runs/maze_longer/rl runs/maze_longer/logs
for s in 3 4; do for m in nbdi spirl; do echo "$m $s"; done; done | xargs -P 2 -L 1 sh -c '
    dst=runs/maze_longer/rl/$0_maze40_v0_s$1
    $NBDI rl --env nbdi/Maze40-v0 --method "$0" --seed "$1" --skills "runs/maze_results/skills_$0" \
        --config "runs/maze_longer/rl/$0_maze40_v0_s0/config.yaml" --steps "$STEPS" --out "$dst" \
        --resume > "runs/maze_longer/logs/$0_s$1.log" 2>&1'
$NBDI report runs/maze_longer/rl/* --out runs/maze_longer/report5
$NBDI behaviour runs/maze_longer/rl/* --episodes 40 --envs 8 --out runs/maze_longer/behaviour_sampled5
cp runs/maze_longer/report5/results.md docs/results/maze_5seeds_results.md
cp runs/maze_longer/report5/skill_lengths.md docs/results/maze_5seeds_skill_lengths.md
cp runs/maze_longer/report5/results.json docs/results/maze_5seeds_results.json
for f in runs/maze_longer/report5/curves_*.png; do cp "$f" "docs/results/5seeds_$(basename "$f")"; done
