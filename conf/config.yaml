# Root config: `singer <command> [overrides]` composes this with the groups below.
defaults:
  - singer_schema
  - drone: default
  - scene: office            # the scene `singer render` shows
  - camera: policy
  - render: torch
  - semantics: minilm
  - perception: semantic_field
  - sim: default
  - planner: rrt_star
  - trajectory: default
  - expert: mpc
  - expert@tree_expert: tree_expert   # the privileged MPC along the tree from any state (evaluation's expert, DAgger)
  - randomization: default
  - dataset: default
  - train: default
  - runtime: default
  - eval: default
  - dagger: default
  - baseline: default
  - queries: office
  - runner: local
  - tracking: default
  - paths: default
  - _self_
  - experiment: quick     # preset applied last: smoke | quick | standard | paper (conf/experiment/)

query: office chair   # the language query of `singer render` (any phrasing; matched against the scene's labels)
pose: []              # [x, y, z, yaw_deg] for `singer render`; empty picks a free view of the query
seed: 0               # root seed; stochastic stages derive theirs from it and their fan-out key
device: cpu           # cpu | cuda (GPU paths are optional; CI has none)
