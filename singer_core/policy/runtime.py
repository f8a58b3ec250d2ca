"""The on-board loop: asynchronous perception, a history ring buffer and SV-Net at the control rate.

Per policy step (20 Hz) for B drones:
1. `observe`: push the onboard measurement [altitude, v, q] into the K+1-sample buffer; if a perception
   update is due (its own clock, 12 Hz by default as on the reference hardware) and a semantic frame
   is given, normalise it against the highest score seen so far in the flight (RunningNormalizer
   "max"), colour it with turbo and make it the latest image. Otherwise the previous image stays.
2. `inputs`: `features.policy_inputs` on the buffer — the function the training pipeline uses.
3. the policy (a torch `SVNet` or an onnxruntime session of its export) -> command u [B, 4].
4. `record`: push u as the previous command of the next step.

A state-input policy (`StateSVNet`, the `policy_state` rung) runs the same loop, rates and history but
reads `step(..., goal=)`, the true body-frame goal [B, 3], where the vision policy reads the latest image.

`step` does all four. State is an explicit `RuntimeState` passed in and out; the runtime object
holds only the policy and parameters. Before K samples exist, the buffer is padded with the first
sample (dt = 1/control_hz, no motion) and `initial_command` (default: the training mean command).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch

from singer_core.errors import SingerError, require
from singer_core.perception import NormalizerState, RunningNormalizer, turbo
from singer_core.perception.clock import advance, perception_due
from singer_core.policy.features import ONBOARD_DIM, PolicyInputs, onboard_from_state, policy_inputs
from singer_core.policy.params import RuntimeParams  # noqa: F401 - its old home, still imported
from singer_core.policy.state_input import GOAL_DIM
from singer_core.policy.svnet import SVNet, SVNetParams


class PolicyRuntimeError(SingerError):
    """The runtime got inputs of the wrong shape or out of order."""


@dataclass(frozen=True)
class RuntimeState:
    """Per-drone loop state (B drones, K history steps).

    t: [B, K+1] s of the buffered samples; onboard: [B, K+1, 8]; prev_u: [B, K, 4] commands held
    between consecutive samples; steps: [B] samples observed; image: [B, 3, H, W] uint8 latest heatmap;
    next_perception_t: [B] s when the next update is due (-inf: now); perception_updates: [B] count;
    normalizer: running range of the semantic score per flight
    """

    t: np.ndarray
    onboard: np.ndarray
    prev_u: np.ndarray
    steps: np.ndarray
    image: np.ndarray
    next_perception_t: np.ndarray
    perception_updates: np.ndarray
    normalizer: NormalizerState

    @property
    def batch(self) -> int:
        return int(self.steps.shape[0])


class _OnnxPolicy:
    def __init__(self, session: Any) -> None:
        self.session = session
        meta = session.get_modelmeta().custom_metadata_map
        require("singer.config" in meta, PolicyRuntimeError, "ONNX session lacks singer.config metadata; "
                "export it with singer_core.policy.export.export_onnx")
        self.cfg = SVNetParams.from_dict(json.loads(meta["singer.config"]), "ONNX metadata singer.config")
        self.action_mean = np.asarray(json.loads(meta["singer.action_mean"]), dtype=np.float32)
        self.float_image = session.get_inputs()[1].type != "tensor(uint8)"

    def __call__(self, x: PolicyInputs, goal: np.ndarray | None = None) -> np.ndarray:
        if goal is not None:
            return self.session.run(["command"], {"history": x.history, "goal": goal, "onboard": x.onboard})[0]
        image = x.image.astype(np.float32) if self.float_image else x.image
        return self.session.run(["command"], {"history": x.history, "image": image, "onboard": x.onboard})[0]


class _TorchPolicy:
    def __init__(self, model: SVNet) -> None:
        self.model = model.eval()
        self.cfg = model.cfg
        self.action_mean = model.action_mean.detach().cpu().numpy().astype(np.float32)
        self.device = next(model.parameters()).device

    @torch.no_grad()
    def __call__(self, x: PolicyInputs, goal: np.ndarray | None = None) -> np.ndarray:
        t = x.to_torch(self.device)
        second = t["image"] if goal is None else torch.from_numpy(goal).to(self.device)
        return self.model(t["history"], second, t["onboard"]).cpu().numpy()


class PolicyRuntime:
    """SV-Net as flown on board (see module docstring). policy: an `SVNet` or an onnxruntime session."""

    def __init__(self, policy: SVNet | Any, params: RuntimeParams | None = None) -> None:
        self.params = params or RuntimeParams()
        self.policy = _TorchPolicy(policy) if isinstance(policy, SVNet) else _OnnxPolicy(policy)
        self.cfg: SVNetParams = self.policy.cfg
        self.normalizer = RunningNormalizer(self.params.normalizer_mode)
        init = self.params.initial_command
        self.initial_command = self.policy.action_mean if init is None else np.asarray(init, dtype=np.float32)

    @property
    def dt(self) -> float:
        return 1.0 / self.params.control_hz

    def reset(self, batch: int) -> RuntimeState:
        """Fresh state for `batch` drones at the start of their flights (empty buffer, no image yet)."""
        require(batch >= 1, PolicyRuntimeError, f"PolicyRuntime.reset: batch must be >= 1, got {batch}")
        k, h, w = self.cfg.history_steps, self.cfg.image_height, self.cfg.image_width
        blank = np.ascontiguousarray(np.moveaxis(turbo(np.zeros((batch, h, w), np.float32)), -1, 1))
        return RuntimeState(
            t=np.zeros((batch, k + 1)), onboard=np.zeros((batch, k + 1, ONBOARD_DIM), np.float32),
            prev_u=np.zeros((batch, k, 4), np.float32), steps=np.zeros(batch, np.int64), image=blank,
            next_perception_t=np.full(batch, -np.inf), perception_updates=np.zeros(batch, np.int64),
            normalizer=self.normalizer.initialize_state(batch),
        )

    def needs_frame(self, state: RuntimeState, t: float | np.ndarray) -> np.ndarray:
        """[B] bool: a perception update is due at time t (render only these drones' frames)."""
        return perception_due(t, state.next_perception_t)

    def observe(self, state: RuntimeState, onboard_obs: np.ndarray, semantic_frame: np.ndarray | None,
                t: float | np.ndarray) -> RuntimeState:
        """Buffer the measurement and run perception if due.

        onboard_obs: [B, 8] [altitude m, v m/s, q xyzw] (or the full state [B, 10]; p_x, p_y are dropped)
        semantic_frame: [B, H, W] raw semantic score, or None when no frame is available this step
        t: s since the flight started, scalar or [B]
        """
        b, k = state.batch, self.cfg.history_steps
        require(np.shape(onboard_obs) in ((b, ONBOARD_DIM), (b, 10)), PolicyRuntimeError,
                f"onboard_obs must be [B={b}, 8] (altitude, v, q) or the full state [B, 10], "
                f"got {np.shape(onboard_obs)}")
        obs = onboard_from_state(onboard_obs)
        tb = np.broadcast_to(np.asarray(t, np.float64), (b,)).copy()
        first = state.steps == 0
        late = ~first & (tb <= state.t[:, -1])
        require(not late.any(), PolicyRuntimeError, f"t must increase between steps; drone {np.argmax(late)} got "
                f"t={tb[np.argmax(late)]} after {state.t[np.argmax(late), -1]}")
        t_hist = np.concatenate([state.t[:, 1:], tb[:, None]], axis=1)
        ob_hist = np.concatenate([state.onboard[:, 1:], obs[:, None]], axis=1)
        pad_t = tb[:, None] - self.dt * np.arange(k, -1, -1)[None]
        t_hist = np.where(first[:, None], pad_t, t_hist)
        ob_hist = np.where(first[:, None, None], obs[:, None], ob_hist)
        prev_u = np.where(first[:, None, None], self.initial_command[None, None], state.prev_u).astype(np.float32)
        new = replace(state, t=t_hist, onboard=ob_hist.astype(np.float32), prev_u=prev_u, steps=state.steps + 1)
        return self._perceive(new, semantic_frame, tb)

    def _perceive(self, state: RuntimeState, frame: np.ndarray | None, t: np.ndarray) -> RuntimeState:
        due = self.needs_frame(state, t)
        if frame is None or not due.any():
            return state
        h, w = self.cfg.image_height, self.cfg.image_width
        frame = np.asarray(frame, dtype=np.float32)
        require(frame.shape == (state.batch, h, w), PolicyRuntimeError,
                f"semantic frame must be [B={state.batch}, {h}, {w}] (the policy's image size), got {frame.shape}")
        norm = state.normalizer
        sub, y = self.normalizer.normalize(NormalizerState(norm.lo[due], norm.hi[due]), frame[due])
        lo, hi = norm.lo.copy(), norm.hi.copy()
        lo[due], hi[due] = sub.lo, sub.hi
        image = state.image.copy()
        image[due] = np.moveaxis(turbo(y), -1, 1)
        period = 1.0 / self.params.perception_hz
        nxt = advance(t, state.next_perception_t, due, period)  # phase-locked; missed slots dropped
        return replace(state, image=image, next_perception_t=nxt, perception_updates=state.perception_updates + due,
                       normalizer=NormalizerState(lo, hi))

    def inputs(self, state: RuntimeState) -> PolicyInputs:
        """Network inputs of the current step (the training pipeline's `policy_inputs`)."""
        return policy_inputs(state.t, state.onboard, state.prev_u, state.image)

    def record(self, state: RuntimeState, u: np.ndarray) -> RuntimeState:
        """Push the command u [B, 4] applied from now until the next step."""
        u = np.asarray(u, dtype=np.float32)
        require(u.shape == (state.batch, 4), PolicyRuntimeError, f"command must be [B={state.batch}, 4], got {u.shape}")
        return replace(state, prev_u=np.concatenate([state.prev_u[:, 1:], u[:, None]], axis=1))

    def step(self, state: RuntimeState, onboard_obs: np.ndarray, semantic_frame: np.ndarray | None,
             t: float | np.ndarray, goal: np.ndarray | None = None) -> tuple[RuntimeState, np.ndarray]:
        """One control step -> (new state, command u [B, 4] [normalized thrust, ω body rad/s]).

        goal: [B, 3] body-frame goal m (`state_input.goal_in_body`), for a state-input policy only (and required there)
        """
        state_input = self.cfg.command_input == "state"
        if state_input:
            require(goal is not None and np.shape(goal) == (state.batch, GOAL_DIM), PolicyRuntimeError,
                    f"a state-input policy needs goal [B={state.batch}, 3] (body-frame goal m) at every step, got "
                    f"{None if goal is None else np.shape(goal)}")
            goal = np.ascontiguousarray(goal, dtype=np.float32)
        else:
            require(goal is None, PolicyRuntimeError, "goal is for a state-input policy; this one reads the heatmap")
        state = self.observe(state, onboard_obs, semantic_frame, t)
        u = np.asarray(self.policy(self.inputs(state), goal), dtype=np.float32)
        return self.record(state, u), u
