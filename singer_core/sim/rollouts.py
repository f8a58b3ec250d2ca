"""Randomised expert rollouts: the MPC flies 2 s windows of shaped RRT* branches under domain
randomisation, in lockstep so the dynamics and collision checks run batched.

Each rollout: θ = (mass, k_th) scaled uniformly (privileged to the expert), a start time along the
trajectory (evenly spread over the branch plus jitter), a perturbed start state (position,
velocity, attitude, then renormalised), then ``window_steps`` control steps. A rollout that
collides, leaves the bounds or diverges from its reference is discarded and counted, never written.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from singer_core.control import MPCExpert
from singer_core.errors import SingerError
from singer_core.geometry import quat_from_axis_angle, quat_mul, quat_normalize
from singer_core.planning.trajectory import Trajectory
from singer_core.sim.params import RandomizationParams, RolloutParams  # noqa: F401 - their old home, still imported
from singer_core.sim.simulator import Simulator


@dataclass
class RolloutBatch:
    """Kept rollouts of one batch of branches (R rollouts of T steps).

    states: [R, T, 10] state at each control step (before its action); actions: [R, T, 4] the
    expert's inputs; theta: [R, 2]; t: [T] s since rollout start; branch_ids, rollout_ids: [R];
    start_times: [R] s along the branch; stats: attempted / kept / discarded counts and MPC failures.
    """

    states: np.ndarray
    actions: np.ndarray
    theta: np.ndarray
    t: np.ndarray
    branch_ids: np.ndarray
    rollout_ids: np.ndarray
    start_times: np.ndarray
    stats: dict = field(default_factory=dict)

    @property
    def num_samples(self) -> int:
        return int(self.states.shape[0] * self.states.shape[1])


def sample_start(
    traj: Trajectory, t0: float, params: RandomizationParams, rng: np.random.Generator
) -> np.ndarray:
    """Perturbed start state x0 [10] around the reference at time t0."""
    k = int(round(t0 / traj.dt))
    x = traj.x_ref[min(k, len(traj.t) - 1)].copy()
    x[:3] += rng.uniform(-params.position_noise, params.position_noise, 3)
    x[3:6] += rng.uniform(-params.velocity_noise, params.velocity_noise, 3)
    axis = rng.normal(size=3)
    angle = np.deg2rad(rng.uniform(0.0, params.attitude_noise_deg))
    x[6:10] = quat_normalize(quat_mul(x[6:10], quat_from_axis_angle(axis, angle)))
    return x


def start_times(duration: float, window_s: float, n: int, jitter: float, rng: np.random.Generator) -> np.ndarray:
    """n start times evenly spread over [0, duration - window] plus uniform ± jitter (clipped)."""
    span = max(0.0, duration - window_s)
    base = (np.arange(n) + 0.5) / n * span
    return np.clip(base + rng.uniform(-jitter, jitter, n), 0.0, span)


def randomized_rollouts(
    trajectories: list[Trajectory],
    branch_ids: list[int],
    sim: Simulator,
    expert: MPCExpert,
    randomization: RandomizationParams,
    params: RolloutParams,
    seed: np.random.SeedSequence,
) -> RolloutBatch:
    """Fly ``rollouts_per_branch`` randomised windows of every trajectory; keep the clean ones."""
    if len(trajectories) != len(branch_ids):
        raise SingerError(f"randomized_rollouts: {len(trajectories)} trajectories but {len(branch_ids)} branch ids")
    drone = sim.drone
    n_rep = randomization.rollouts_per_branch
    steps = params.window_steps
    window_s = steps * drone.dt
    x0s, thetas, refs, meta, noises = [], [], [], [], []
    noise_std = np.array([randomization.thrust_noise, *[randomization.rate_noise] * 3])
    for traj, bid in zip(trajectories, branch_ids):
        rng = np.random.default_rng(np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, int(bid))))
        # A separate stream for command noise: changing the noise leaves starts and θ as they were.
        noise_rng = np.random.default_rng(np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, int(bid), 1)))
        span = traj.duration + randomization.goal_hold_s
        for rep, t0 in enumerate(start_times(span, window_s, n_rep, randomization.time_jitter, rng)):
            theta = drone.theta * np.array([rng.uniform(*randomization.mass_scale), rng.uniform(*randomization.k_th_scale)])
            x0s.append(sample_start(traj, float(t0), randomization, rng))
            if noise_std.any():  # per branch and repetition: independent of batching
                noises.append(noise_rng.normal(size=(steps, 4)) * noise_std)
            thetas.append(theta)
            refs.append((traj, int(round(t0 / traj.dt))))
            meta.append((int(bid), rep, float(t0)))
    r = len(x0s)
    if r == 0:
        raise SingerError("randomized_rollouts: no trajectories to fly")
    theta = np.array(thetas)
    state = sim.reset(np.array(x0s), theta)
    controllers = [expert.initialize_state() for _ in range(r)]
    states = np.empty((r, steps, 10))
    actions = np.empty((r, steps, 4))
    err = np.zeros(r)
    failures = 0
    for k in range(steps):
        states[:, k] = state.x
        for i, (traj, k0) in enumerate(refs):
            x_ref, u_ref = traj.window(k0 + k, expert.horizon, theta[i])
            err[i] = max(err[i], float(np.linalg.norm(state.x[i, :3] - x_ref[0, :3])))
            controllers[i], actions[i, k], info = expert.solve(controllers[i], state.x[i], x_ref, u_ref, theta[i])
            failures += int(not info.success)
        applied = actions[:, k]
        if noises:  # DART: fly the perturbed command, keep the expert's clean one as the label
            applied = np.clip(applied + np.stack([n[k] for n in noises]), drone.u_min, drone.u_max)
        state, _ = sim.step(state, applied)
    diverged = (err > params.max_tracking_error) | ~np.isfinite(states).all(axis=(1, 2))
    bad = state.collided | state.out_of_bounds | diverged
    keep = ~bad
    ids = np.array([m[0] for m in meta], np.int32)
    reps = np.array([m[1] for m in meta], np.int32)
    stats = {
        "attempted": r,
        "kept": int(keep.sum()),
        "discarded_collision": int((state.collided & ~diverged).sum()),
        "discarded_out_of_bounds": int((state.out_of_bounds & ~state.collided & ~diverged).sum()),
        "discarded_diverged": int(diverged.sum()),
        "mpc_solves": r * steps,
        "mpc_failures": failures,
    }
    return RolloutBatch(
        states=states[keep].astype(np.float32),
        actions=actions[keep].astype(np.float32),
        theta=theta[keep].astype(np.float32),
        t=(np.arange(steps) * drone.dt).astype(np.float32),
        branch_ids=ids[keep],
        rollout_ids=(ids[keep] * n_rep + reps[keep]).astype(np.int32),
        start_times=np.array([m[2] for m in meta])[keep],
        stats=stats,
    )
