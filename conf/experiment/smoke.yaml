# @package _global_
# Smoke preset (the test suite): one scene, one query, a tiny tree, a handful of rollouts, small images.
queries:
  targets:
    - {scene: office, query: office chair}
planner:
  iterations: 300
  branches:
    num_branches: 2
randomization:
  rollouts_per_branch: 2
runner:
  branches_per_batch: 1
camera:
  width: 64
  height: 36
dataset:
  image_width: 64
  image_height: 36
  shard_windows: 4
train:
  epochs_history: 2
  epochs_command: 2
  max_batches_per_epoch: 4
  cpu_threads: 1
eval:
  splits:
    - name: easy
      targets:
        - {scene: office, query: office chair}
  trials_per_split: 2
  batch_size: 2
  duration_s: 4.0
  video_trials: 1
expert:
  codegen: false  # the suite skips the ~20 s compile per artifacts root (codegen's solves: tests/control/test_mpc.py)
