# Closed-loop evaluation protocol (singer_core.evaluation.EvalParams). Splits follow the SINGER paper:
#   easy:   training scenes and queries (conf/queries/office.yaml)
#   medium: a training scene with queries not trained on there (office has only the training queries above)
#   hard:   an unseen scene with unseen queries
splits:
  - name: easy
    targets:
      - {scene: office, query: office chair}
      - {scene: office, query: potted plant}
  - name: medium
    targets:
      - {scene: office, query: red armchair}
      - {scene: office, query: meeting table}
  - name: hard
    targets:
      - {scene: living_room, query: armchair}
      - {scene: living_room, query: red ball}
trials_per_split: 20       # per controller, spread evenly over the split's targets (Wilson CI ~ +-20 % at n = 20)
batch_size: 8              # trials flown in lockstep: one batched render per control step
duration_s: 15.0           # s, max flight time (5.5 m at the baseline's 1 m/s takes ~6 s plus turning)
start_distance: [3.0, 6.0] # m from the query centroid; > sim.goal_radius so no trial starts in the goal region
yaw_jitter_deg: 15.0       # heading offset from facing the centroid, uniform +-, kept only if it stays in view
altitude: [1.0, 2.0]       # m above the floor: start height = centroid height clamped here (planner.altitude)
altitude_jitter: 0.2       # m, uniform +- on the start height
start_clearance: 0.6       # m from solid Gaussians at the start (3 drone radii)
still_speed: 0.1           # m/s; a trial ends after hovering below this speed ...
still_rate: 0.1            # rad/s; ... and this turn rate ...
still_time_s: 2.0          # ... for this long
seed: 0                    # root seed of starts and theta (per split and target)
video_trials: 2            # trials per split and controller kept for rollouts.mp4
controllers: [expert, policy_state, policy, baseline]  # the ladder on the same trials: privileged tree expert (the ceiling), command head on the true goal (no perception), vision policy, baseline
