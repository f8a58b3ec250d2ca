# Tree expert (singer_core.control.tree_expert.TreeExpertParams): the privileged MPC (conf/expert/mpc.yaml) flying
# the query's RRT* tree from any state: the evaluation's `expert` controller and DAgger's labeller.
# Not an option of the `expert` group: compose it beside it with `- expert@tree_expert: tree_expert` in the defaults.
candidates: 8              # nearest tree nodes considered from the drone's position
link_clearance: 0.3        # m; a node counts as reachable if the straight segment drone -> node keeps this far from solids
link_check: 0.1            # m; sample spacing along that segment
waypoint_tolerance: 0.25   # m; waypoints of the drone-prefixed branch closer than this are merged (planner.branches.dedup_tolerance)
hold_radius: 0.2           # m; within this of the tree's root the reference is a hover at the root
replan_period_s: 1.0       # s; closed loop re-plans at least this often (0: only on tracking error)
replan_error: 0.5          # m; closed loop re-plans when the drone is farther than this from its reference
lead_time_s: 0.4           # s; the lead point p + v * this: where a moving drone will be flying straight on
lead_speed_ratio: 0.8      # try the lead point when joining straight would start slower than this x the drone's speed (0: never)
