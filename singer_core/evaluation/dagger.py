"""DAgger's core (Ross et al. 2011): fly a mixture of expert and policy, label what it visited with the expert.

A round i flies π_i = β_i π* + (1 − β_i) π̂_i from randomised starts in the training scenes: at every
control step and for every flight, the expert's command with probability β, else the policy's
(`MixedController`, flown by `fly_trials`, which keeps each flight's true states in TrialResult.states).
Every visited state is then labelled by the expert from that state alone (`TreeExpert.relabel`: nearest
reachable tree edge -> branch -> reference from the state's velocity -> privileged MPC), and the flights are
cut into windows of the dataset's length (`dagger_batch`), in the `RolloutBatch` layout the expert
rollouts use, so the perceive and shard stages turn them into shards unchanged. β = 1 is the expert
alone, β = 0 the policy alone (plain DAgger after its first round).

A stage round, sketched (one MPC per thread):

    ctrl = MixedController(PolicyRuntime(onnx_session(...), cfg.runtime), ExpertController(expert, trees, opacity), beta)
    x0, theta = sample_starts(task, setup, params, rng, n)
    trials = fly_trials(ctrl, task, setup, params, x0, theta, name=f"dagger{k}")
    batch = dagger_batch(expert, ExpertMap.build(tree, scene.opaque_points(opacity)), trials, window_steps)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from singer_core.control.tree_expert import ExpertMap, TreeExpert
from singer_core.errors import ConfigError
from singer_core.evaluation.closed_loop import EvalTask, EvaluationError, TrialResult, split_seed
from singer_core.evaluation.expert import ExpertController, ExpertFlights
from singer_core.sim.rollouts import RolloutBatch


@dataclass(frozen=True)
class MixedFlights:
    """State of a batch of mixed flights: the policy runtime's, the expert's, the coin generator (seeded per
    task) and how many commands each flight took from the expert."""

    policy: Any
    expert: ExpertFlights | None  # None when β = 0: the expert is never asked
    rng: np.random.Generator
    expert_steps: np.ndarray


class MixedController:
    """A PrivilegedController flying β π* + (1 − β) π̂ (module docstring).

    runtime: a singer_core.policy.PolicyRuntime; expert: the ExpertController of the same targets (None flies
    the policy alone: beta must be 0); beta in [0, 1]; seed: root of the per-task coin streams. The policy observes
    every step and its history records the command actually applied, so it sees its own flight as it will on board.
    """

    privileged = True
    perceives = True

    def __init__(self, runtime: Any, expert: ExpertController | None, beta: float, seed: int = 0) -> None:
        if not (math.isfinite(beta) and 0.0 <= beta <= 1.0):
            raise ConfigError(f"dagger beta must be in [0, 1], got {beta}")
        if expert is None and beta > 0.0:
            raise ConfigError(f"dagger beta {beta} mixes in the expert's commands, but no expert was given")
        self.runtime, self.expert, self.beta, self.seed = runtime, expert, float(beta), seed

    def reset(self, batch: int, task: EvalTask) -> MixedFlights:
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(split_seed(f"{task.scene.name}|{task.query}"),)))
        expert = self.expert.reset(batch, task) if self.beta > 0.0 else None  # β = 0 never asks the expert
        return MixedFlights(self.runtime.reset(batch), expert, rng, np.zeros(batch, np.int64))

    def act(self, state: MixedFlights, obs: Mapping[str, np.ndarray]) -> tuple[MixedFlights, np.ndarray]:
        cfg, sem = self.runtime.cfg, obs["semantic"]
        if sem is not None and tuple(sem.shape[1:]) != (cfg.image_height, cfg.image_width):
            raise EvaluationError(f"the policy sees {cfg.image_width}x{cfg.image_height} images but the camera renders "
                                  f"{sem.shape[2]}x{sem.shape[1]}; set camera.width/height to the policy's image size")
        onboard = np.concatenate([obs["altitude"][:, None], obs["velocity"], obs["quat"]], axis=1).astype(np.float32)
        rs = self.runtime.observe(state.policy, onboard, sem, obs["t"])
        u = np.asarray(self.runtime.policy(self.runtime.inputs(rs)), dtype=np.float64)
        es, take = state.expert, np.zeros(len(u), bool)
        if self.beta > 0.0:
            take = state.rng.random(len(u)) < self.beta
            es, u_expert = self.expert.act(state.expert, obs)
            u = np.where(take[:, None], u_expert, u)
        rs = self.runtime.record(rs, u.astype(np.float32))
        return MixedFlights(rs, es, state.rng, state.expert_steps + (take & obs["active"])), u


def window_starts(steps: int, window: int) -> list[int]:
    """Start indices of windows of `window` samples covering samples 0..steps-1: aligned to the end (where
    flights reach the goal or crash), plus one from 0 when the length is not a multiple (overlapping)."""
    if steps < window:
        return []
    starts = list(range(steps - window, -1, -window))[::-1]
    return starts if starts[0] == 0 else [0, *starts]


def dagger_batch(expert: TreeExpert, emap: ExpertMap, trials: Sequence[TrialResult], window_steps: int,
                 dt: float | None = None) -> RolloutBatch:
    """Expert labels of the states the trials visited, as windows in the expert rollouts' layout.

    trials: flown with fly_trials (TrialResult.states [T+1, 10], theta); the states before each action
    (0..T-1, the final state has none) are cut into windows of window_steps (`window_starts`); flights
    shorter than a window are skipped. Returns RolloutBatch with actions = the expert's labels, branch_ids
    and rollout_ids = the trial numbers (a flight's windows share them, so a split by rollout keeps a
    flight on one side), start_times = each window's start in its flight (s); stats count windows,
    labels, failed MPC solves and fallback references.
    """
    dt = expert.drone.dt if dt is None else dt
    states, actions, thetas, ids, t0s = [], [], [], [], []
    failures = fallbacks = skipped = 0
    for tr in trials:
        if tr.states is None:
            raise EvaluationError(f"trial {tr.trial} of '{tr.query}' has no states; fly it with fly_trials")
        visited = np.asarray(tr.states[:-1], dtype=np.float64)
        starts = window_starts(len(visited), window_steps)
        if not starts:
            skipped += 1
            continue
        theta = np.asarray(tr.theta, dtype=np.float64)
        need = np.unique(np.concatenate([np.arange(s, s + window_steps) for s in starts]))
        out = expert.relabel(emap, visited[need], theta)
        labels = np.full((len(visited), 4), np.nan)
        labels[need] = out.actions
        failures, fallbacks = failures + int((~out.success).sum()), fallbacks + int(out.fallbacks.sum())
        for s in starts:
            states.append(visited[s: s + window_steps]), actions.append(labels[s: s + window_steps])
            thetas.append(theta), ids.append(tr.trial), t0s.append(s * dt)
    r = len(states)
    stats = {"windows": r, "labels": r * window_steps, "flights": len(trials), "flights_too_short": skipped,
             "mpc_failures": failures, "fallback_references": fallbacks}
    ids_a = np.asarray(ids, np.int32)
    return RolloutBatch(
        states=np.asarray(states, np.float32).reshape(r, window_steps, 10),
        actions=np.asarray(actions, np.float32).reshape(r, window_steps, 4),
        theta=np.asarray(thetas, np.float32).reshape(r, 2), t=(np.arange(window_steps) * dt).astype(np.float32),
        branch_ids=ids_a, rollout_ids=ids_a.copy(),
        start_times=np.asarray(t0s, np.float64), stats=stats,
    )
