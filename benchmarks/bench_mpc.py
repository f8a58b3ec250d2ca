"""MPC solve time: the fast path (Gauss-Newton SQP + HPIPM) vs CasADi + IPOPT on the same problems.

    python -m benchmarks.bench_mpc [--horizon-s 2.0] [--no-codegen] [--cpu 0]

Problem set: closed-loop flights of shaped branches (nominal start, perturbed start, randomised
mass/k_th) flown by the fast path; every (state, reference, theta) it met is then replayed by each
solver, each warm-starting from its own previous solution as in closed loop. Runs on one core
(affinity pinned, BLAS threads 1). Prints median and p90 ms per solve, the IPOPT/fast ratio and
how far each solver's applied inputs are from IPOPT's (the fast path is one SQP iteration per step).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf
from threadpoolctl import threadpool_limits

from singer_core.control.mpc import MPCExpert, MPCParams
from singer_core.dynamics.quadrotor import DroneParams, step
from singer_core.geometry import quat_from_euler, quat_mul
from singer_core.planning.trajectory import TrajectoryParams, shape_trajectory

CONF = Path(__file__).resolve().parents[1] / "conf"
BRANCHES = [
    (np.array([[0, 0, -1.5], [2, 0.5, -1.5], [3, 2, -1.5], [2.5, 4, -1.5], [4, 5, -1.5]]), np.array([5, 5.5, -0.8])),
    (np.array([[0, 0, -1.2], [1.5, -1.0, -1.2], [3.5, -0.5, -1.2], [4.0, 1.5, -1.2]]), np.array([4.5, 2.5, -0.5])),
]


def _load(cls, path: Path):
    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(cls), OmegaConf.load(path)))


def collect_problems(expert: MPCExpert, drone: DroneParams, seed: int = 0, branches: int | None = None) -> list[list[tuple]]:
    """Closed-loop episodes flown by `expert` over the first `branches` of BRANCHES (all by default): lists of
    (x, x_ref, u_ref, theta) per control step."""
    rng = np.random.default_rng(seed)
    tp = _load(TrajectoryParams, CONF / "trajectory" / "default.yaml")
    episodes = []
    for path, centroid in BRANCHES[:branches]:
        traj = shape_trajectory(path.astype(float), centroid.astype(float), tp, drone)
        for case in ("nominal", "perturbed", "randomised"):
            x = traj.x_ref[0].copy()
            theta = drone.theta.copy()
            if case == "perturbed":
                x[:3] += rng.uniform(-0.4, 0.4, 3)
                x[3:6] += rng.uniform(-0.4, 0.4, 3)
                x[6:10] = quat_mul(quat_from_euler(*rng.uniform(-0.3, 0.3, 3)), x[6:10])
            if case == "randomised":
                theta = theta * rng.uniform(0.7, 1.3, 2)
            state, episode = expert.initialize_state(), []
            for k in range(len(traj.t)):
                x_ref, u_ref = traj.window(k, expert.horizon, theta)
                episode.append((x.copy(), x_ref, u_ref, theta))
                state, u, _ = expert.solve(state, x, x_ref, u_ref, theta)
                x = step(drone, x[None], u[None], theta)[0]
            episodes.append(episode)
    return episodes


def replay(expert: MPCExpert, episodes: list[list[tuple]]) -> tuple[np.ndarray, np.ndarray, int]:
    """Solve every problem in order, warm-starting within an episode: (ms [n], inputs [n, 4], failures)."""
    times, inputs, failures = [], [], 0
    for episode in episodes:
        state = expert.initialize_state()
        for x, x_ref, u_ref, theta in episode:
            state, u, info = expert.solve(state, x, x_ref, u_ref, theta)
            times.append(info.solve_time_s * 1e3)
            inputs.append(u)
        failures += state.failures
    return np.array(times), np.array(inputs), failures


def run(
    horizon_s: float | None = None, codegen: bool = True, cpu: int = 0, branches: int | None = None
) -> dict[str, dict[str, float]]:
    """Benchmark on one core: {solver label: {median_ms, p90_ms, failures, max_du_thrust, max_du_rates}}.

    The process is pinned to `cpu` only while it runs (the affinity is restored), so a caller such as
    `singer bench` keeps all its cores for the suites after this one.
    """
    prev = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {cpu})
    try:
        return _run_pinned(horizon_s, codegen, branches)
    finally:
        os.sched_setaffinity(0, prev)


def _run_pinned(horizon_s: float | None, codegen: bool, branches: int | None) -> dict[str, dict[str, float]]:
    drone = _load(DroneParams, CONF / "drone" / "default.yaml")
    base = _load(MPCParams, CONF / "expert" / "mpc.yaml")
    base = dataclasses.replace(base, codegen=False, **({} if horizon_s is None else {"horizon_s": horizon_s}))
    experts = {"sqp_hpipm, CasADi VM": MPCExpert(base, drone)}
    if codegen:
        experts["sqp_hpipm, compiled C"] = MPCExpert(dataclasses.replace(base, codegen=True), drone)
    experts["ipopt (reference)"] = MPCExpert(dataclasses.replace(base, solver="ipopt"), drone)
    results, inputs = {}, {}
    with threadpool_limits(limits=1):
        episodes = collect_problems(experts["sqp_hpipm, CasADi VM"], drone, branches=branches)
        for label, expert in experts.items():
            replay(expert, episodes[:1])  # first calls allocate; keep them out of the figures
            times, inputs[label], failures = replay(expert, episodes)
            results[label] = {
                "median_ms": float(np.median(times)), "p90_ms": float(np.percentile(times, 90)),
                "failures": failures, "problems": len(times), "horizon_steps": expert.horizon,
            }  # fmt: skip
    for label, u in inputs.items():
        du = np.abs(u - inputs["ipopt (reference)"])
        results[label].update(max_du_thrust=float(du[:, 0].max()), max_du_rates=float(du[:, 1:].max()))
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon-s", type=float, default=None, help="override expert.horizon_s (s)")
    parser.add_argument("--no-codegen", action="store_true", help="skip the compiled-C variant (needs gcc)")
    parser.add_argument("--cpu", type=int, default=0, help="core to pin to")
    args = parser.parse_args()
    results = run(args.horizon_s, not args.no_codegen, args.cpu)
    ref = results["ipopt (reference)"]
    print(f"MPC solve time on one core (cpu {args.cpu}): N = {ref['horizon_steps']} steps, {ref['problems']} problems")
    header = f"{'solver':<24}{'median ms':>10}{'p90 ms':>9}{'ipopt/this':>11}{'fails':>6}"
    print(f"  {header}{'max|du| thrust':>16}{'rates':>9}")
    for label, r in results.items():
        ratio = ref["median_ms"] / r["median_ms"]
        print(f"  {label:<24}{r['median_ms']:>10.3f}{r['p90_ms']:>9.3f}{ratio:>10.1f}x{r['failures']:>6d}"
              f"{r['max_du_thrust']:>16.1e}{r['max_du_rates']:>9.1e}")  # fmt: skip


if __name__ == "__main__":
    main()
