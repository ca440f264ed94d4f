# The paper's threshold ablation on the 40x40 maze: NBDI with decision points above the 95th, 97th
# and 99th percentile of the novelty (docs/scale-out.md). The three members share the data, the
# novelty module and the SPiRL and SAC agents; each has its own labels, NBDI skills and NBDI agents.
#   nbdi sweep configs/sweep_threshold.yaml --dry-run        # 3 members: the stages after sharing
#   nbdi sweep configs/sweep_threshold.yaml --backend ray    # on a local Ray instance or a cluster
pipeline: configs/maze_results.yaml
out: runs/sweep_threshold
grid:
  label_percentile: [95, 97, 99]
