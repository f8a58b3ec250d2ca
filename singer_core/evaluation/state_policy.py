"""The evaluation's `policy_state` rung: SV-Net's command head fed the true body-frame goal, behind the Controller
protocol.

The state variant (`singer_core.policy.StateSVNet`, trained on the same dataset with the query's centroid in the
body frame in place of the vision feature) runs through the same on-board loop as the vision policy (the
`PolicyRuntime`: 20 Hz commands, the history ring buffer, the same initial command). Instead of the heatmap it reads,
every step, `goal_in_body(true state, task centroid)`: a `PrivilegedController` that needs no rendering. Beside the
vision policy on the same trials it separates what the command head learned (control) from what the vision
feature gives it (perception):

    runtime = PolicyRuntime(onnx_session(".../onnx_state/<key>/policy.onnx"), cfg.runtime)
    evaluate({"policy_state": StatePolicyController(runtime), "policy": ...}, {split: tasks}, setup, cfg.eval)
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from singer_core.evaluation.closed_loop import EvalTask, EvaluationError
from singer_core.policy.runtime import PolicyRuntime, RuntimeState
from singer_core.policy.state_input import goal_in_body


class StatePolicyController:
    """A PrivilegedController: `PolicyRuntime.step` of a state-input policy with goal = the centroid in the body
    frame of the true state (obs["state"], obs["target"]); the on-board measurements as the vision policy gets them."""

    privileged = True
    perceives = False

    def __init__(self, runtime: PolicyRuntime) -> None:
        if runtime.cfg.command_input != "state":
            raise EvaluationError(f"the policy_state rung needs a state-input policy (command_input 'state'), this one "
                                  f"reads '{runtime.cfg.command_input}'; export the train_command_state checkpoint")
        self.runtime = runtime

    def reset(self, batch: int, task: EvalTask) -> RuntimeState:
        return self.runtime.reset(batch)

    def act(self, state: RuntimeState, obs: Mapping[str, Any]) -> tuple[RuntimeState, np.ndarray]:
        onboard = np.concatenate([obs["altitude"][:, None], obs["velocity"], obs["quat"]], axis=1).astype(np.float32)
        goal = goal_in_body(obs["state"], obs["target"])
        return self.runtime.step(state, onboard, None, obs["t"], goal=goal)
