# The kitchen experiment of docs/results/kitchen.md: NBDI vs SPiRL vs flat SAC on the ordered
# kitchen task nbdi/KitchenMKBL-v0 (microwave -> kettle -> bottom burner -> light switch).
#   nbdi pipeline configs/kitchen_results.yaml
# Data: 600 scripted-expert episodes of 3-4 subtasks in varied orders, never the downstream order
# (`nbdi collect kitchen`). A budget that fits a 2-core CPU: 100k env steps per agent, 3 seeds.
out: runs/kitchen_results
collector: kitchen
collect:
  episodes: 600
  workers: 2
  # the clean expert the committed numbers ran (the default now injects noise, docs/skills.md)
  action_noise: [0.0, 0.0]
  start_posture: 0.0
novelty: {}                      # kitchen preset (30-d state), early stopping
label_percentile: 97.0
skills:
  epochs: 10                     # alpha 5e-4 (kitchen preset); H = 30 (nbdi), 10 (spirl)
skills_nbdi:
  model: {termination_head: shared}  # the committed numbers' head (the default now: separate)
envs: [nbdi/KitchenMKBL-v0]      # 280 steps, +1 per subtask in order
rl:
  # the implementation the committed numbers ran (sac.update=auto now picks the compiled bf16 update,
  # measured to learn alike, docs/rl.md; drop this line to use it)
  sac: {update: analytic, precision: fp32}
  steps: 100000
  envs: 8
  learning_starts: 5000
  log_interval: 5000
  eval_interval: 20000
  eval_episodes: 8
  checkpoint_interval: 20000
rl_nbdi:
  sac: {target_divergence: 5.0}  # delta for the kitchen (SPEC)
rl_spirl:
  sac: {target_divergence: 5.0}
rl_sac:
  updates_per_choice: 0.125      # one update per lock-step of the 8 environments
methods: [nbdi, spirl, sac]
seeds: [0, 1, 2]
parallel: 2
