#!/bin/sh
# The 30x30 SPiRL and NBDI runs of docs/results/maze.md from 100k to 300k env steps
# (make_maze_longer.sh on the 30x30 maze, each run on one torch thread). About 75 minutes.
MAZE=30 THREADS=${THREADS:-1} exec sh "$(dirname "$0")/make_maze_longer.sh"
