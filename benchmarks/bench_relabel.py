"""DAgger labels: `TreeExpert.relabel` ms a label on the pre-speed-up path and on today's, same states, one process.

    python -m benchmarks.bench_relabel [--states 200] [--repeats 3]

"before" is the code as it was before the fast-relabel branch: its SQP loop (numpy round trips, keyword calls) and
speed profile (numpy scalars), verbatim below and swapped in by `legacy_path`, on CasADi's virtual machine
(expert.codegen false). "after (VM)" is today's code with the same settings; "after" adds compiled QP
data, as `dagger_fly` builds its expert (expert.codegen, on by default). The variants run interleaved, `--repeats` times
(median), so a load that changes during the run hits each alike; wall and process CPU time are both printed, with
the machine, its cores and the load average. Labels are compared: nodes, success and fallbacks must be equal, the
commands' largest difference is printed (0 when bit-identical).

World: bench_planner's synthetic room (walls, floor, ceiling, eight boxes); tree: RRT* (conf/planner) rooted at the
first box; states: the MPC flying home from the tree's farthest leaves (randomised mass, k_th), every second state,
pushed off (position ±0.4 m, velocity ±0.6 m/s) as a policy's own flights stray.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import os
import statistics
import time
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

import singer_core.control.mpc as mpc_module
import singer_core.planning.trajectory as trajectory_module
from benchmarks.bench_planner import CENTROID, HI, LO, synthetic_room
from benchmarks.suite import machine_info
from singer_core.control import ExpertMap, MPCExpert, MPCParams, TreeExpert, TreeExpertParams, track
from singer_core.dynamics import DroneParams
from singer_core.planning import RRTStar, RRTStarParams, TrajectoryParams, shape_trajectory
from singer_core.planning.branches import dedup_waypoints

CONF = Path(__file__).resolve().parents[1] / "conf"


def _load(cls, path: Path):
    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(cls), OmegaConf.load(path)))


# --- the path before fast-relabel, verbatim (commit 234da5f) --------------------------------------------------------
def legacy_sqp(self, w, p, iters):
    """MPCExpert._sqp before fast-relabel."""
    outcome = mpc_module._Outcome
    if iters == 0:
        return outcome(w, None, False, "no SQP iterations allowed (expert.sqp_iter)", 0, math.nan, math.nan)
    w, step_norm, lam, model_cost = w.copy(), math.inf, None, math.nan
    for it in range(1, iters + 1):
        h, g, a, gap, cost = self._qp_data(w, p)
        rhs = -np.asarray(gap).ravel()
        try:
            sol = self._qp(h=h, g=g, a=a, lba=rhs, uba=rhs, lbx=self._lbw - w, ubx=self._ubw - w)
        except RuntimeError as err:
            return outcome(w, None, False, f"QP error: {str(err).splitlines()[-1][:120]}", it, math.nan, math.nan)
        stats = self._qp.stats()
        d = np.asarray(sol["x"]).ravel()
        if not stats.get("success", False) or not np.all(np.isfinite(d)):
            status = f"QP failed: HPIPM status {stats.get('return_status', 'unknown')}"
            return outcome(w, None, False, status, it, math.nan, math.nan)
        w += d
        lam = np.asarray(sol["lam_a"]).ravel()
        step_norm = float(np.max(np.abs(d)))
        model_cost = float(cost) + float(sol["cost"])
        if step_norm < self.params.sqp_step_tol:
            return outcome(w, lam, True, "converged", it, step_norm, model_cost)
    ok = not self.params.sqp_require_convergence
    status = "iteration limit" if ok else "not converged (expert.sqp_require_convergence)"
    return outcome(w, lam, ok, status, iters, step_norm, model_cost)


def legacy_speed_profile(kappa, ds, v_max, a_max, v_start=0.0):
    """planning.trajectory._speed_profile before fast-relabel."""
    v_cap2 = np.minimum(v_max**2, a_max / np.maximum(kappa, 1e-9))
    v2 = v_cap2.copy()
    v2[0] = min(v_start**2, v_cap2[0])
    v2[-1] = 0.0
    for order in (range(1, len(v2)), range(len(v2) - 2, -1, -1)):  # forward, then backward pass
        for i in order:
            j = i - 1 if order.step == 1 else i + 1
            a_t = math.sqrt(max(a_max**2 - (kappa[j] * v2[j]) ** 2, 0.0))
            v2[i] = min(v2[i], v2[j] + 2.0 * a_t * ds)
    return np.sqrt(v2)


@contextlib.contextmanager
def legacy_path():
    """Inside: the SQP loop and speed profile as they were before fast-relabel (build the MPC without codegen)."""
    saved = MPCExpert._sqp, trajectory_module._speed_profile
    MPCExpert._sqp, trajectory_module._speed_profile = legacy_sqp, legacy_speed_profile
    try:
        yield
    finally:
        MPCExpert._sqp, trajectory_module._speed_profile = saved


# --- the case ---------------------------------------------------------------------------------------------------------
def make_expert(codegen: bool) -> TreeExpert:
    drone = _load(DroneParams, CONF / "drone" / "default.yaml")
    mpc = dataclasses.replace(_load(MPCParams, CONF / "expert" / "mpc.yaml"), codegen=codegen)
    return TreeExpert(_load(TreeExpertParams, CONF / "expert" / "tree_expert.yaml"), MPCExpert(mpc, drone),
                      _load(TrajectoryParams, CONF / "trajectory" / "default.yaml"))


def make_case(expert: TreeExpert, states: int, seed: int = 0) -> tuple[ExpertMap, np.ndarray, np.ndarray]:
    """(expert map, states [M, 10], theta [M, 2]): see the module docstring."""
    solid = synthetic_room()
    planner = _load(RRTStarParams, CONF / "planner" / "rrt_star.yaml")
    tree = RRTStar(planner).build(solid, LO, HI, CENTROID, np.random.default_rng(seed))
    emap = ExpertMap.build(tree, solid)
    rng, drone = np.random.default_rng(seed), expert.drone
    xs, ths = [], []
    for leaf in np.argsort(-tree.cost)[:8]:
        path = dedup_waypoints(tree.nodes[tree.path_to_root(int(leaf))], expert.params.waypoint_tolerance)
        traj = shape_trajectory(path, tree.centroid, expert.trajectory, drone)
        theta = drone.theta * rng.uniform(0.8, 1.2, 2)
        flown = track(expert.mpc, drone, traj, traj.x_ref[0], theta).x[:-1:2]
        xs.append(flown), ths.append(np.tile(theta, (len(flown), 1)))
    x, th = np.concatenate(xs), np.concatenate(ths)
    pick = rng.choice(len(x), min(states, len(x)), replace=False)
    x, th = x[pick], th[pick]
    x[:, :3] += rng.uniform(-0.4, 0.4, (len(x), 3))
    x[:, 3:6] += rng.uniform(-0.6, 0.6, (len(x), 3))
    return emap, x, th


def parts(expert: TreeExpert, emap: ExpertMap, x: np.ndarray, th: np.ndarray) -> tuple[float, float, float]:
    """ms a label of (joining the tree, shaping the references, the cold MPC solves), the relabel's work in parts."""
    t0 = time.perf_counter()
    nodes = expert.choose_nodes(emap, x[:, :3])
    anchors, led = expert.lead_points(emap, x)
    lead_nodes = expert.choose_nodes(emap, anchors)
    t1 = time.perf_counter()
    refs = [expert.reference(emap, x[i], int(nodes[i]), anchors[i] if led[i] else None, int(lead_nodes[i]))[0]
            for i in range(len(x))]
    t2 = time.perf_counter()
    for i, ref in enumerate(refs):
        x_ref, u_ref = ref.window(0, expert.mpc.horizon, th[i])
        expert.mpc.solve(expert.mpc.initialize_state(), x[i], x_ref, u_ref, th[i])
    t3 = time.perf_counter()
    return tuple(1e3 * t / len(x) for t in (t1 - t0, t2 - t1, t3 - t2))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)

    m = machine_info()
    print(f"machine: {m['cpu']}, {m['cores']} cores ({m['cores_usable']} usable); load {os.getloadavg()}", flush=True)
    t0 = time.perf_counter()
    variants = {"before": make_expert(False), "after (VM)": make_expert(False)}
    variants["after"] = make_expert(True)
    print(f"experts built in {time.perf_counter() - t0:.1f} s (compiling the QP data unless cached)", flush=True)
    emap, x, th = make_case(variants["after (VM)"], args.states)
    print(f"{len(x)} states, tree of {emap.tree.num_nodes} nodes", flush=True)

    def run(name: str):
        ctx = legacy_path() if name == "before" else contextlib.nullcontext()
        with ctx:
            w, c = time.perf_counter(), time.process_time()
            out = variants[name].relabel(emap, x, th)
            return out, 1e3 * (time.perf_counter() - w) / len(x), 1e3 * (time.process_time() - c) / len(x)

    wall, cpu, outs = {k: [] for k in variants}, {k: [] for k in variants}, {}
    split = {"before": [], "after": []}
    for _ in range(args.repeats):
        for name in variants:
            outs[name], w, c = run(name)
            wall[name].append(w), cpu[name].append(c)
        with legacy_path():
            split["before"].append(parts(variants["before"], emap, x, th))
        split["after"].append(parts(variants["after"], emap, x, th))

    ref = outs["before"]
    print(f"{'path':<12}{'wall ms/label':>15}{'CPU ms/label':>14}{'speed-up':>10}   labels vs before")
    for name in variants:
        o, med = outs[name], statistics.median(wall[name])
        same = (np.array_equal(o.nodes, ref.nodes) and np.array_equal(o.success, ref.success)
                and np.array_equal(o.fallbacks, ref.fallbacks))
        diff = np.abs(o.actions - ref.actions).max(axis=0)
        word = "bit-identical" if np.array_equal(o.actions, ref.actions) and same else \
            f"nodes/success/fallbacks equal: {same}, max |du| {diff.tolist()}"
        print(f"{name:<12}{med:>15.2f}{statistics.median(cpu[name]):>14.2f}"
              f"{statistics.median(wall['before']) / med:>9.2f}x   {word}")
    for name, runs in split.items():
        j, s, q = (statistics.median(r[i] for r in runs) for i in range(3))
        print(f"  {name}: join the tree {j:.2f} ms | shape references {s:.2f} ms | cold MPC {q:.2f} ms (wall, median)")
    print(f"MPC failures {int((~ref.success).sum())}, fallback references {int(ref.fallbacks.sum())}; "
          f"load after {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
