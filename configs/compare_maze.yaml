# Whether ending skills at decision points is what helps (the termination issue's comparison on the
# 40x40 maze): NBDI against its own skills with the head ignored (nbdi-fixed: same data, labels and
# fit, fixed H = 30), SPiRL (H 10), SPiRL at NBDI's mean executed length (spirl-fixed-25: the
# closed-loop mean of NBDI's default head on this data is 24.3 steps, docs/skills_termination.md)
# and flat SAC; 5 pipeline seeds, each its own skill fits (seed_scope: skills) and agents.
#   nbdi study compare --only maze          (resumable; about 15 hours on 2 cores)
# Headline, fixed before the runs: the sampled policy's evaluations over the second half
# (report/paired.md: NBDI minus each control, paired by seed, 95 % bootstrap), with the final and
# the mean-choice figures beside it. Skill fits: 10x the results' budget (100 x 150 steps) on the
# novelty module's frozen convolutions (docs/skills.md, "Fast image fits"); each fit's held-out
# curve is its metrics.csv.
out: runs/compare_maze
collect:
  episodes: 200
novelty: {}
label_percentile: 97.0
skills:
  epochs: 100
  steps_per_epoch: 150
  view_convs: novelty
envs: [nbdi/Maze40-v0]
rl:
  steps: 300000
  envs: 8
  learning_starts: 5000
  log_interval: 5000
  eval_interval: 20000
  eval_episodes: 8
  checkpoint_interval: 20000
  eval_policy: both
rl_sac:
  updates_per_choice: 0.125      # flat SAC: one update per lock-step of the 8 environments
methods: [nbdi, nbdi-fixed, spirl, spirl-fixed-25, sac]
seeds: [0, 1, 2, 3, 4]
seed_scope: skills
parallel: 2
