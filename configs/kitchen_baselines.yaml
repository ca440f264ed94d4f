# The paper's kitchen subset of the baselines and ablations (docs/results/baselines/baselines.md) on
# nbdi/KitchenMKBL-v0: terminating criteria (chi(s), chi(a|s)), NoTermDistr, cumulative sum, the
# threshold (90, 95, 99; 97 is nbdi), avg-fixed SPiRL (25, the paper's kitchen average) and the flat
# baselines, at the budget of configs/kitchen_results.yaml (200k env steps per skill agent, 150k
# flat), 3 seeds. Every section is kitchen_results.yaml's and so is `out`: the data, novelty model,
# NBDI and SPiRL skills and the nbdi / spirl / sac agents of docs/results/kitchen/kitchen.md are reused.
#   nbdi pipeline configs/kitchen_baselines.yaml --dry-run
#   nbdi pipeline configs/kitchen_baselines.yaml    (resumable; ~13 more agents x 3 seeds, ~25 min each)
#   nbdi study baselines --only kitchen --set 'methods=[nbdi-p90,nbdi-p99]'   (some methods only, recorded)
out: runs/kitchen_results
collector: kitchen
collect:
  episodes: 600
  workers: 2
  action_noise: [0.0, 0.0]
  start_posture: 0.0
novelty: {}
label_percentile: 97.0
skills:
  epochs: 10
envs: [nbdi/KitchenMKBL-v0]
rl:
  steps: 200000
  envs: 8
  learning_starts: 5000
  log_interval: 10000
  eval_interval: 25000
  eval_episodes: 8
  checkpoint_interval: 25000
  eval_policy: both
rl_nbdi:
  sac: {target_divergence: 5.0}
rl_spirl:
  sac: {target_divergence: 5.0}
rl_sac:
  steps: 150000
  updates_per_choice: 0.125
methods: [nbdi, spirl, sac, sac-novelty, bc-sac, iql-sac, nbdi-state, nbdi-action, nbdi-cumsum, nbdi-notermdistr,
          nbdi-p90, nbdi-p95, nbdi-p99, spirl-fixed-25]
seeds: [0, 1, 2]
# one skill fit shared by the seeds' agents (the records on the results pages were made so)
seed_scope: rl
parallel: 2
