#!/bin/sh
# NBDI on the 40x40 maze: the RL code against the skill model (docs/results/maze.md, "One skill
# model decides NBDI's result on the 40x40 maze"). docs/results/maze.md's NBDI (code 3323ef1, its
# own skill model) reached the goal in 3 of 5 seeds; the baselines grid's NBDI (runs/maze_baselines,
# today's code, a skill model fit on this machine from the same demonstrations) in none. This runs,
# into runs/maze_nbdi_draws:
#   1. the rl code of commit 3323ef1 (a git worktree) on the grid's NBDI skill model, seeds 0 and 1;
#   2. two more draws of that skill model (`nbdi skills fit --seed 1 | 2`, the grid's data, labels and
#      skills_nbdi settings), each with today's NBDI agent, seeds DRAW_SEEDS (default 0);
#   3. the control: the same two draws of SPiRL's skill model (`--mode spirl`, the grid's skills_spirl
#      settings), each with today's SPiRL agent, seeds DRAW_SEEDS;
#   4. every skill model's prior before any update, 96 evaluation episodes;
# then the table docs/results/maze_nbdi_draws.md. Needs runs/maze_baselines (data.h5,
# novelty/labels.h5, skills_nbdi, skills_spirl). Each step is skipped or resumed when done or
# started: rerun it after a stop. About 5 hours of one core (a 300k NBDI run ~20 min, a 300k SPiRL
# run ~55 min, a skill fit ~14 min).
set -eu
NBDI=${NBDI:-.venv/bin/nbdi}
PY=${PY:-.venv/bin/python}
DRAW_SEEDS=${DRAW_SEEDS:-0}
G=runs/maze_baselines
OUT=runs/maze_nbdi_draws
mkdir -p $OUT/logs $OUT/zero_shot
cat > $OUT/rl.yaml <<EOF
steps: 300000
envs: 8
learning_starts: 5000
log_interval: 5000
eval_interval: 20000
eval_episodes: 8
checkpoint_interval: 20000
threads: 1
EOF

# 1. commit 3323ef1's rl on the grid's skill model
[ -d $OUT/code_3323ef1 ] || git worktree add --detach $OUT/code_3323ef1 3323ef1
[ -d $OUT/skills_grid_for_3323ef1 ] || $PY docs/results/maze_nbdi_draws.py convert $G/skills_nbdi $OUT/skills_grid_for_3323ef1
for s in 0 1; do
    run=$OUT/rl_3323ef1_grid_skills_s$s
    # finished: its replay buffer is gone, so that code's --resume would fail
    if [ -f $run/metrics.csv ] && tail -n 1 $run/metrics.csv | grep -q '^300000,'; then continue; fi
    resume=""; [ -f $run/config.yaml ] && resume="--resume"
    PYTHONPATH=$OUT/code_3323ef1 $PY -m nbdi rl --env nbdi/Maze40-v0 --method nbdi --seed $s \
        --skills $OUT/skills_grid_for_3323ef1 --config $OUT/rl.yaml --out $run $resume > $OUT/logs/rl_3323ef1_s$s.log 2>&1
    rm -f $run/checkpoints/replay_*.npz
done

# 2. two more draws of the skill model, each with today's NBDI agent
for k in 1 2; do
    $NBDI --threads 1 skills fit --data $G/data.h5 --labels $G/novelty/labels.h5 --mode nbdi \
        --config $G/configs/skills_nbdi.yaml --seed $k --out $OUT/skills_seed$k --resume > $OUT/logs/skills_seed$k.log 2>&1
    for s in $DRAW_SEEDS; do
        $NBDI rl --env nbdi/Maze40-v0 --method nbdi --seed $s --skills $OUT/skills_seed$k --config $OUT/rl.yaml \
            --out $OUT/rl_skills_seed${k}_s$s --resume > $OUT/logs/rl_skills_seed${k}_s$s.log 2>&1
    done
done

# 3. the control: the same draws of SPiRL's skill model, each with today's SPiRL agent
for k in 1 2; do
    $NBDI --threads 1 skills fit --data $G/data.h5 --mode spirl --config $G/configs/skills_spirl.yaml --seed $k \
        --out $OUT/skills_spirl_seed$k --resume > $OUT/logs/skills_spirl_seed$k.log 2>&1
    for s in $DRAW_SEEDS; do
        $NBDI rl --env nbdi/Maze40-v0 --method spirl --seed $s --skills $OUT/skills_spirl_seed$k --config $OUT/rl.yaml \
            --out $OUT/rl_spirl_skills_seed${k}_s$s --resume > $OUT/logs/rl_spirl_skills_seed${k}_s$s.log 2>&1
    done
done

# 4. the priors before any update (one lock-step, no update, 96 evaluation episodes)
for skills in $G/skills_nbdi $OUT/skills_seed1 $OUT/skills_seed2 $G/skills_spirl $OUT/skills_spirl_seed1 \
              $OUT/skills_spirl_seed2; do
    name=$(basename $skills); method=nbdi
    case $name in
        skills_nbdi) name=skills_grid ;;
        skills_spirl) name=skills_spirl_grid; method=spirl ;;
        skills_spirl_*) method=spirl ;;
    esac
    [ -f $OUT/zero_shot/$name/metrics.csv ] || $NBDI --threads 1 rl --env nbdi/Maze40-v0 --method $method --seed 0 \
        --skills $skills --steps 8 --set learning_starts=9 --set eval_episodes=96 --set checkpoint_interval=0 \
        --out $OUT/zero_shot/$name --overwrite > $OUT/logs/zero_shot_$name.log 2>&1
done
$PY docs/results/maze_nbdi_draws.py table $OUT > docs/results/maze_nbdi_draws.md
