"""The evaluation's `expert` rung: the privileged tree expert behind the Controller protocol.

It flies the same starts and θ as the policy and the baseline (`evaluate` pairs them), but reads the
true state and θ (a `PrivilegedController`) and each target's RRT* tree: the ceiling of what imitating
it can reach. A stage builds one per split:

    mpc = MPCExpert(cfg.expert, cfg.drone)                      # one per thread
    expert = TreeExpert(cfg.tree_expert, mpc, cfg.trajectory)
    trees = {(t.scene, t.query): Tree.load(...) for t in split.targets}   # a tree per target (grow one
    ctrl = ExpertController(expert, trees, cfg.sim.collision_min_opacity)  # with cfg.planner if none)
    evaluate({"expert": ctrl, "policy": ..., "baseline": ...}, {split: tasks}, setup, cfg.eval)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from singer_core.control.tree_expert import ExpertMap, TreeExpert, TreeExpertState
from singer_core.evaluation.closed_loop import EvalTask, EvaluationError
from singer_core.planning.rrt_star import Tree


@dataclass(frozen=True)
class ExpertFlights:
    """State of a batch of expert flights: the task's map and one TreeExpertState per flight."""

    emap: ExpertMap
    drones: tuple[TreeExpertState, ...]

    @property
    def plans(self) -> list[int]:
        """References planned per flight so far."""
        return [d.plans for d in self.drones]


class ExpertController:
    """A PrivilegedController: TreeExpert.step per running flight on the true state and θ.

    trees: (scene name, query) -> that target's tree (tree.centroid is the object's centroid);
    collision_min_opacity: sim.collision_min_opacity, which Gaussians are solid for the link checks.
    """

    privileged = True
    perceives = False

    def __init__(self, expert: TreeExpert, trees: Mapping[tuple[str, str], Tree], collision_min_opacity: float) -> None:
        self.expert, self.trees, self.collision_min_opacity = expert, dict(trees), collision_min_opacity

    def reset(self, batch: int, task: EvalTask) -> ExpertFlights:
        key = (task.scene.name, task.query)
        if key not in self.trees:
            raise EvaluationError(f"the expert has no tree for query '{task.query}' in scene '{task.scene.name}' "
                                  f"(it has {sorted(self.trees)}); grow one per evaluation target with the planner")
        tree = self.trees[key]
        if np.linalg.norm(tree.centroid - np.asarray(task.target)) > 1e-6:
            raise EvaluationError(f"the tree for '{task.query}' in '{task.scene.name}' is rooted at centroid "
                                  f"{np.round(tree.centroid, 3).tolist()}, but the task located it at "
                                  f"{np.round(task.target, 3).tolist()}; grow the tree from the same centroid")
        emap = ExpertMap.build(tree, task.scene.opaque_points(self.collision_min_opacity))
        return ExpertFlights(emap, tuple(self.expert.initialize_state() for _ in range(batch)))

    def act(self, state: ExpertFlights, obs: Mapping[str, np.ndarray]) -> tuple[ExpertFlights, np.ndarray]:
        x, theta, active = obs["state"], obs["theta"], obs["active"]
        u = np.tile([self.expert.drone.hover_thrust, 0.0, 0.0, 0.0], (len(x), 1))
        drones = list(state.drones)
        for i in np.flatnonzero(active):
            drones[i], u[i], _ = self.expert.step(state.emap, drones[i], x[i], theta[i])
        return ExpertFlights(state.emap, tuple(drones)), u
