# @package _global_
# Quick preset (the README's main job): a real but small end-to-end run, <= 10 min on 2 CPU cores.
queries:
  targets:
    - {scene: office, query: office chair}
    - {scene: office, query: potted plant}
planner:
  iterations: 1500
  branches:
    num_branches: 12
randomization:
  rollouts_per_branch: 8
runner:
  branches_per_batch: 6
train:
  epochs_history: 15
  epochs_command: 15
  lr: 1.0e-3             # ~60 Adam steps per epoch here: the paper's 1e-4 is for ~14k steps per epoch
  vision_input_pool: 2   # 64x36 into the CNN: a quarter of its cost, so more epochs fit in the 10 minutes
  cpu_threads: 1
eval:
  trials_per_split: 8
  batch_size: 8
  duration_s: 12.0
dagger:
  rounds: 1              # one DAgger round on the policy's own flights: easy 40 % -> 90 % goal (20 trials, docs/flight.md)
