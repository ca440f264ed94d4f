# The maze experiment of docs/results/maze/maze.md: NBDI vs SPiRL vs flat SAC on the unseen 40x40 maze.
#   nbdi pipeline configs/maze_results.yaml        (about 70 minutes on 2 cores)
# A small budget that fits a 2-core CPU: 200 demonstration episodes (SPiRL used many more),
# 100k env steps per agent (the paper trains for millions), 3 seeds.
# The times above ran every agent's critic on the views; since sac.critic_obs (auto: the state
# alone on the maze, as SPiRL's) flat agents run ~4.9x and skill agents ~1.4-1.6x as many env
# steps per second (docs/rl.md, "Image agents"), so the agents' share of these hours shrinks by
# about that much (not rerun end to end). The committed records ran the views: add
# --set rl.sac.critic_obs=views to reproduce them.
out: runs/maze_results
collect:
  episodes: 200
novelty: {}                      # paper sizes (maze preset), early stopping
label_percentile: 97.0
skills:
  epochs: 10
  steps_per_epoch: 150
skills_nbdi:
  # the termination head the committed numbers ran: on the decoder's trunk (the default now is a
  # separate head that leaves the skills to the action loss, docs/skills.md; drop this to use it)
  model: {termination_head: shared}
envs: [nbdi/Maze40-v0]           # success within 0.45 of the goal (gymnasium-robotics)
rl:
  steps: 100000
  envs: 8
  learning_starts: 5000
  log_interval: 5000
  eval_interval: 20000
  eval_episodes: 8
  checkpoint_interval: 20000
rl_sac:
  updates_per_choice: 0.125      # one update per lock-step of the 8 environments
methods: [nbdi, spirl, sac]
seeds: [0, 1, 2]
# one skill fit shared by the seeds' agents (the records on the results pages were made so)
seed_scope: rl
parallel: 2
