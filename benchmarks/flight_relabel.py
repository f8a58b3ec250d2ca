"""What one DAgger label costs, and where: `TreeExpert.relabel` on off-branch states of a training target, split into
joining the tree, shaping the reference, and the cold MPC solve; side by side in this process, with ratios.

    python benchmarks/flight_relabel.py --artifacts DIR [--states 150] [-- override ...]

DIR: a stage store holding the config's training trees and rollouts (`singer generate` with the same overrides).
The states are the target's expert rollout states pushed off the branches (position ±0.5 m, velocity ±1 m/s: where a
policy's own flights go), on a fixed seed. Also timed: the reference's clearance check with a bounded k-d tree query
(what `_shape` does) against the unbounded one (same answer), the MPC with code generation (`expert.codegen`, same
labels), and warm-starting each solve from the previous state's solution (fewer iterations?).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--artifacts", type=Path, required=True)
    ap.add_argument("--states", type=int, default=150)
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args(argv)

    from flows.config import load_config
    from flows.plan import make_plan
    from singer_core.control import ExpertMap, MPCExpert, TreeExpert
    from singer_core.planning import Tree
    from tasks.rollouts import load_rollouts
    from tasks.scene import load_scene
    from tasks.stage import StageContext

    load0 = os.getloadavg()[0]
    cfg = load_config([f"paths.artifacts={args.artifacts}", *args.overrides])
    plan, ctx = make_plan(cfg), StageContext(str(args.artifacts))
    tp = plan.targets[0]
    scene = load_scene(ctx.store.path("scene", tp.scene.key))
    tree = Tree.load(ctx.store.path("tree", tp.tree.key) / "tree.npz")
    emap = ExpertMap.build(tree, scene.opaque_points(cfg.sim.collision_min_opacity))
    ro = load_rollouts(ctx.store.path("rollouts", tp.rollouts[0].key))
    rng = np.random.default_rng(0)
    flat, theta = ro["states"].reshape(-1, 10).astype(np.float64), np.repeat(ro["theta"], ro["states"].shape[1], axis=0)
    pick = rng.choice(len(flat), args.states, replace=False)
    x, th = flat[pick].copy(), theta[pick].astype(np.float64)
    x[:, :3] += rng.uniform(-0.5, 0.5, (len(x), 3))
    x[:, 3:6] += rng.uniform(-1.0, 1.0, (len(x), 3))
    print(f"{len(x)} states of '{tp.query}' ({tp.scene_name}); load {load0:.2f}", flush=True)

    expert = TreeExpert(cfg.tree_expert, MPCExpert(dataclasses.replace(cfg.expert, codegen=False), cfg.drone),
                        cfg.trajectory)
    t0 = time.perf_counter()
    out = expert.relabel(emap, x, th)
    total = time.perf_counter() - t0

    t0 = time.perf_counter()  # the same work in parts
    nodes = expert.choose_nodes(emap, x[:, :3])
    anchors, led = expert.lead_points(emap, x)
    lead_nodes = expert.choose_nodes(emap, anchors)
    t_join = time.perf_counter() - t0
    t0 = time.perf_counter()
    refs = [expert.reference(emap, x[i], int(nodes[i]), anchors[i] if led[i] else None, int(lead_nodes[i]))[0]
            for i in range(len(x))]
    t_ref = time.perf_counter() - t0
    windows = [r.window(0, expert.mpc.horizon, th[i]) for i, r in enumerate(refs)]

    def solve_all(mpc: MPCExpert, warm: bool) -> tuple[np.ndarray, float, float]:
        u, iters, state = np.empty((len(x), 4)), 0, mpc.initialize_state()
        t0 = time.perf_counter()
        for i, (x_ref, u_ref) in enumerate(windows):
            new, u[i], info = mpc.solve(state if warm else mpc.initialize_state(), x[i], x_ref, u_ref, th[i])
            iters += info.iterations
            state = new if warm else state
        return u, time.perf_counter() - t0, iters / len(x)

    u_cold, t_mpc, it_cold = solve_all(expert.mpc, False)
    u_cg, t_cg, _ = solve_all(MPCExpert(dataclasses.replace(cfg.expert, codegen=True), cfg.drone), False)
    cold10 = dataclasses.replace(cfg.expert, codegen=False)
    u_warm, t_warm, it_warm = solve_all(MPCExpert(dataclasses.replace(cold10, sqp_iter=cold10.sqp_cold_iter),
                                                  cfg.drone), True)
    need = cfg.drone.radius + cfg.trajectory.clearance_margin
    pts = [r.position for r in refs]
    t0 = time.perf_counter()
    bounded = [bool(np.any(emap.solid.query(p, distance_upper_bound=need)[0] < need)) for p in pts]
    t_bounded = time.perf_counter() - t0
    t0 = time.perf_counter()
    unbounded = [bool(emap.solid.query(p)[0].min() < need) for p in pts]
    t_unbounded = time.perf_counter() - t0

    ms = lambda t: 1e3 * t / len(x)  # noqa: E731 - per label
    print(f"relabel: {ms(total):.1f} ms a label ({int((~out.success).sum())} MPC failures, "
          f"{int(out.fallbacks.sum())} fallback references)")
    print(f"  join the tree {ms(t_join):.2f} ms | shape references {ms(t_ref):.1f} ms | cold MPC {ms(t_mpc):.1f} ms "
          f"({it_cold:.1f} SQP iterations) -> MPC {t_mpc / (t_join + t_ref + t_mpc):.0%} of the label")
    print(f"  labels identical to the parts': {np.array_equal(out.actions, u_cold)}")
    print(f"  MPC codegen: {ms(t_cg):.1f} ms ({t_mpc / t_cg:.2f}x), max label difference {np.abs(u_cg - u_cold).max():.1e}")
    print(f"  MPC warm-started from the previous state: {ms(t_warm):.1f} ms ({it_warm:.1f} iterations, "
          f"{t_mpc / t_warm:.2f}x), max label difference {np.abs(u_warm - u_cold).max(axis=0).round(4).tolist()}")
    print(f"  clearance check: bounded query {ms(t_bounded):.2f} ms vs unbounded {ms(t_unbounded):.2f} ms "
          f"({t_unbounded / max(t_bounded, 1e-12):.1f}x), same answers: {bounded == unbounded}")
    print(f"load average before {load0:.2f}, after {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
