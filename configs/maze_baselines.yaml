# The paper's baselines and ablations on the unseen 40x40 maze (docs/results/baselines/baselines.md): every
# method of the registry (nbdi/methods.py) that runs here, 3 seeds, on the data, novelty module and
# training budgets of configs/maze_results.yaml.
#   nbdi pipeline configs/maze_baselines.yaml --dry-run   # the stages, shared ones once
#   nbdi pipeline configs/maze_baselines.yaml             # resumable: rerun the same command after a stop
# Budget: the main comparisons (flat baselines, terminating criteria, relative novelty,
# cumulative sum, SPiRL) at 300k env steps, as the 300k sections of docs/results/maze/maze.md;
# NoTermDistr and the threshold and fixed-length sweeps at 100k. Measured on this 2-core machine,
# two agents side by side: per 100k env steps ~23 min for a flat agent (one image-SAC update per
# lock-step of the 8 environments), ~18 min for SPiRL, ~7 min for NBDI (fewer, longer skills:
# fewer updates), ~60 min for NoTermDistr (short skills: many updates). The main grid is ~12
# hours (4 flat x 3 seeds x ~70 min, SPiRL 3 x ~55, 5 NBDI-like x 3 x ~21, NoTermDistr 3 x ~60,
# halved by the two slots), the sweeps ~1.3 hours, the data, novelty module (~28 min), 12 skill
# models (~8 min each) and 2 offline policies ~1.2 hours: ~14.5 hours in all. NBDI's 97th
# percentile is the nbdi runs (read at 100k for the sweep).
# (An AVX-512 machine of the same 2 cores runs faster: novelty module ~7 min, NoTermDistr ~27 min
# per 100k, a flat agent ~48 min per 300k, two agents side by side.)
# The times above ran every agent's critic on the views; since sac.critic_obs (auto: the state
# alone on the maze, as SPiRL's) flat agents run ~4.9x and skill agents ~1.4-1.6x as many env
# steps per second (docs/rl.md, "Image agents"), so the agents' share of these hours shrinks by
# about that much (not rerun end to end). The committed records ran the views: add
# --set rl.sac.critic_obs=views to reproduce them.
out: runs/maze_baselines
collect:
  episodes: 200
novelty: {}                      # paper sizes (maze preset), early stopping; chi(s) distilled (default)
label_percentile: 97.0
skills:
  epochs: 10
  steps_per_epoch: 150
skills_nbdi:
  # the termination head of configs/maze_results.yaml (on the decoder's trunk): at this budget the
  # default separate head does not learn to fire on the maze (held-out F1 0.03, recall 1 %, so every
  # NBDI variant would run fixed 30-step skills); the shared one reached F1 0.45 (docs/skills.md)
  model: {termination_head: shared}
offline:
  steps: 5000                    # bc-sac / iql-sac's offline policies: ~28 passes over the 46k transitions
envs: [nbdi/Maze40-v0]
rl:
  steps: 300000
  envs: 8
  learning_starts: 5000
  log_interval: 5000
  eval_interval: 20000
  eval_episodes: 8
  checkpoint_interval: 20000
rl_sac:
  updates_per_choice: 0.125      # flat methods: one update per lock-step of the 8 environments
rl_methods:                      # the sweeps' smaller budget
  # NoTermDistr too: the ICM ends its skills after 2.6-7.8 steps on average (docs/results/
  # baselines.md), ~1,200 choices and as many updates per 5k env steps against NBDI's ~210, so
  # 300k would take ~3 hours per seed here
  nbdi-notermdistr: {steps: 100000}
  nbdi-p90: {steps: 100000}
  nbdi-p95: {steps: 100000}
  nbdi-p99: {steps: 100000}
  spirl-fixed-20: {steps: 100000}
  spirl-fixed-26: {steps: 100000}  # the paper's avg-fixed length on the maze
  spirl-fixed-30: {steps: 100000}
methods: [nbdi, spirl, sac, sac-novelty, bc-sac, iql-sac, nbdi-state, nbdi-action, nbdi-cumsum,
          nbdi-notermdistr, relative-novelty, nbdi-p90, nbdi-p95, nbdi-p99, spirl-fixed-20, spirl-fixed-26,
          spirl-fixed-30]
seeds: [0, 1, 2]
# one skill fit shared by the seeds' agents (the records on the results pages were made so)
seed_scope: rl
parallel: 2
