"""Where does the policy leave the expert? The ladder in small, and the expert's labels along the policy's flights.

    python benchmarks/flight_policy_vs_expert.py --dataset DIR/dataset.zarr [--checkpoint command.pt]
        [--artifacts DIR] [--trials 20] [--splits easy] [--out DIR] [-- override ...]

Trains SV-Net on the dataset with conf/train (unless --checkpoint names a trained command-stage checkpoint),
exports it to ONNX and flies it, the classical baseline and the tree expert on the evaluation's own trials
(same starts and θ). The policy is flown through a privileged recorder that only records the true state at
each step (the policy itself sees what it always sees: same commands). Every `--every`-th visited state is
then labelled by the expert (`TreeExpert.relabel`: what a DAgger round would train on), and per band of
distance to the object it prints the command gap |u_policy - u_expert| and the speed gap: the policy's
speed 0.5 s later against the speed the expert's reference plans 0.5 s ahead. A policy that cannot stop
shows a positive speed gap near the goal region.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.flight_ladder_expert import prepare_targets, tree_expert_params  # noqa: E402

AHEAD = 10  # control steps: 0.5 s at 20 Hz


class Recorder:
    """A PrivilegedController around a plain one: records the true state, θ and its command each step,
    passes the on-board observations through unchanged (the wrapped controller ignores the extra keys)."""

    privileged, perceives = True, True

    def __init__(self, inner) -> None:
        self.inner, self.flights = inner, []

    def reset(self, batch, task):
        self.flights.append({"task": task, "x": [], "u": [], "active": [], "theta": None})
        return self.inner.reset(batch)

    def act(self, state, obs):
        state, u = self.inner.act(state, obs)
        f = self.flights[-1]
        f["x"].append(obs["state"].copy()), f["u"].append(np.asarray(u, np.float64).copy())
        f["active"].append(obs["active"].copy())
        f["theta"] = obs["theta"].copy()
        return state, u


def compare(expert, emap, flight, every: int, bands) -> list[dict]:
    """Rows (band, |du| thrust, |du| rates, speed gap) for the recorded states of one batch of flights."""
    x, u, active = (np.stack(flight[k], axis=1) for k in ("x", "u", "active"))  # [B, T, ...]
    rows = []
    c = np.asarray(flight["task"].target)
    for i in range(x.shape[0]):
        steps = np.flatnonzero(active[i])[::every]
        if not len(steps):
            continue
        labels = expert.relabel(emap, x[i, steps], flight["theta"][i]).actions
        for j, k in enumerate(steps):
            ref, _ = expert.reference(emap, x[i, k])
            planned = float(np.linalg.norm(ref.velocity[min(AHEAD, len(ref.t) - 1)]))
            later = x[i, min(k + AHEAD, active[i].nonzero()[0][-1])]
            d = float(np.linalg.norm(x[i, k, :3] - c))
            band = next(name for name, lo, hi in bands if lo <= d < hi)
            rows.append({"band": band, "du_thrust": abs(u[i, k, 0] - labels[j, 0]),
                         "du_rates": float(np.abs(u[i, k, 1:] - labels[j, 1:]).max()),
                         "speed_gap": float(np.linalg.norm(later[3:6])) - planned, "speed": float(np.linalg.norm(x[i, k, 3:6]))})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", type=Path, required=True)
    ap.add_argument("--checkpoint", type=Path, default=None, help="a trained command.pt (skips training)")
    ap.add_argument("--artifacts", type=Path, default=None, help="stage cache with the training trees")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--splits", default="easy")
    ap.add_argument("--every", type=int, default=4, help="label every n-th visited state (0: no labels)")
    ap.add_argument("--controllers", default="expert,policy,baseline", help="which controllers fly (policy always)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/flight_policy_vs_expert"))
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args(argv)

    from flows.config import load_config
    from singer_core.control import ExpertMap, MPCExpert, TreeExpert
    from singer_core.control.baseline import BaselineController
    from singer_core.evaluation import ExpertController, FlightSetup, PolicyController, evaluate, summarize
    from singer_core.evaluation.report import markdown_table, write_report
    from singer_core.policy import PolicyRuntime, export_onnx, load_checkpoint, onnx_session, train

    torch.set_num_threads(1)
    load0 = os.getloadavg()
    cfg = load_config(args.overrides)
    args.out.mkdir(parents=True, exist_ok=True)
    ckpt = args.checkpoint
    if ckpt is None:
        t0 = time.perf_counter()
        result = train(args.dataset, cfg.train, args.out / "train")
        ckpt = Path(result.checkpoints["command"])
        print(f"trained in {time.perf_counter() - t0:.0f} s: best val loss {result.best_val_loss}", flush=True)
    model, _ = load_checkpoint(ckpt)
    session = onnx_session(export_onnx(model, args.out / "policy.onnx"))

    wanted = [s for s in args.splits.split(",") if s]
    scenes, tasks, trees, sources = prepare_targets(cfg, wanted, args.artifacts)
    expert = TreeExpert(tree_expert_params(), MPCExpert(cfg.expert, cfg.drone), cfg.trajectory)
    recorder = Recorder(PolicyController(PolicyRuntime(session, cfg.runtime)))
    controllers = {"expert": ExpertController(expert, trees, cfg.sim.collision_min_opacity), "policy": recorder,
                   "baseline": BaselineController(cfg.baseline, cfg.drone, cfg.camera)}
    keep = set(args.controllers.split(",")) | {"policy"}
    controllers = {k: v for k, v in controllers.items() if k in keep}
    setup = FlightSetup(cfg.drone, cfg.camera, cfg.render, cfg.sim, cfg.perception, cfg.randomization, cfg.device)
    params = dataclasses.replace(cfg.eval, trials_per_split=args.trials, video_trials=0)
    trials = []
    for name, ts in tasks.items():
        t1 = time.perf_counter()
        trials += evaluate(controllers, {name: ts}, setup, params)
        print(f"{name}: flown in {time.perf_counter() - t1:.0f} s", flush=True)
    summary = summarize(trials)
    print("\n" + markdown_table(summary))
    pol = [t for t in trials if t.controller == "policy"]
    print(f"{'split':7} {'query':15} {'#':>3} {'outcome':10} {'t_goal':>6} {'in_goal':>7} {'v_end':>5} {'d_min':>5} {'d_end':>5}")
    for t in pol:
        print(f"{t.split:7} {t.query[:15]:15} {t.trial:3d} {t.outcome:10} "
              f"{'-' if t.time_to_goal is None else f'{t.time_to_goal:.1f}':>6} {t.time_in_goal:7.2f} {t.final_speed:5.2f} "
              f"{t.min_distance:5.2f} {t.final_distance:5.2f}")

    g = cfg.sim.goal_radius
    bands = [(f"< {g:.1f} m", 0.0, g), (f"{g:.1f}-3 m", g, 3.0), ("3-4.5 m", 3.0, 4.5), (">= 4.5 m", 4.5, np.inf)]
    maps: dict[int, ExpertMap] = {}
    rows = []
    t2 = time.perf_counter()
    for f in recorder.flights if args.every > 0 else []:
        task = f["task"]
        if id(task) not in maps:
            maps[id(task)] = ExpertMap.build(trees[(task.scene.name, task.query)],
                                             task.scene.opaque_points(cfg.sim.collision_min_opacity))
        rows += compare(expert, maps[id(task)], f, args.every, bands)
    print(f"\nexpert labels on {len(rows)} policy states in {time.perf_counter() - t2:.0f} s "
          f"(every {args.every}th step; speed gap: policy speed 0.5 s later minus the expert's planned speed 0.5 s ahead)")
    print(f"{'distance band':14} {'n':>5} {'speed':>6} {'|du| f':>7} {'|du| w':>7} {'speed gap':>10} {'gap>0.3':>8}")
    table = {}
    for name, _, _ in bands:
        r = [x for x in rows if x["band"] == name]
        if not r:
            continue
        arr = {k: np.array([x[k] for x in r]) for k in ("du_thrust", "du_rates", "speed_gap", "speed")}
        table[name] = {"n": len(r), "median_speed": float(np.median(arr["speed"])),
                       "median_du_thrust": float(np.median(arr["du_thrust"])),
                       "median_du_rates": float(np.median(arr["du_rates"])),
                       "median_speed_gap": float(np.median(arr["speed_gap"])),
                       "share_speed_gap_gt_0.3": float(np.mean(arr["speed_gap"] > 0.3))}
        m = table[name]
        print(f"{name:14} {m['n']:5d} {m['median_speed']:6.2f} {m['median_du_thrust']:7.3f} {m['median_du_rates']:7.2f} "
              f"{m['median_speed_gap']:10.2f} {m['share_speed_gap_gt_0.3']:8.2f}")
    load1 = os.getloadavg()
    print(f"load average before {tuple(round(v, 2) for v in load0)}, after {tuple(round(v, 2) for v in load1)}")
    write_report(trials, args.out, scenes, fps=cfg.drone.control_hz, goal_radius=g,
                 extra={"trees": sources, "label_gaps": table, "loadavg": [load0, load1], "checkpoint": str(ckpt)})
    (args.out / "label_gaps.json").write_text(json.dumps(table, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
