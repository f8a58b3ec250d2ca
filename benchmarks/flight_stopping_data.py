"""Does the expert data show arrival and hover at the goal? Figures from a generated stage cache.

    python benchmarks/flight_stopping_data.py --artifacts DIR [--goal-radius 2.0] [--out DIR]

Reads the cache a `singer generate paths.artifacts=DIR` run left (trajectories, rollouts and centroids,
joined by the stage records' upstream keys) and reports, over every kept 2 s window sample:
- where the reference ends: at rest? how far from the object (the tree root on the r1 circle)?
- the share of samples within the goal region (sim.goal_radius of the centroid), and of those slow there
  (< 0.3 and < 0.1 m/s), the share in the braking phase (the last 1.5 s of the reference) and in the
  hover appended past its end (randomization.goal_hold_s);
- how many windows contain the arrival (the reference's end inside the window) or start after it;
- speed against distance to the object, in the distance bands the evaluation starts from (3-6 m);
- the approach headings at arrival relative to the root's direction from the object.
It writes stopping.json and stopping.png (speed vs distance, distance histograms) under --out.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np


def _records(cache: Path, stage: str) -> dict[str, dict]:
    return {p.parent.name: json.loads(p.read_text()) for p in sorted((cache / stage).glob("*/stage.json"))}


def load(cache: Path) -> list[dict]:
    """One dict per rollout batch: states [R, T, 10], start_times [R], branch_ids [R], durations [B],
    ends [B, 3] (reference end positions), end_speed [B], centroid [3], query."""
    trajs, cents = _records(cache, "trajectories"), _records(cache, "centroid")
    out = []
    for key, rec in _records(cache, "rollouts").items():
        tkey = rec["upstream"]["trajectories"]
        ckey = trajs[tkey]["upstream"]["centroid"]
        with np.load(cache / "rollouts" / key / "rollouts.npz") as z:
            ro = {k: z[k] for k in ("states", "start_times", "branch_ids")}
        with np.load(cache / "trajectories" / tkey / "trajectories.npz") as z:
            n = int(z["count"])
            durations = np.array([float(z[f"t_{i}"][-1]) for i in range(n)])
            ends = np.stack([z[f"position_{i}"][-1] for i in range(n)])
            end_speed = np.array([float(np.linalg.norm(z[f"velocity_{i}"][-1])) for i in range(n)])
            arrive = [z[f"velocity_{i}"][-20:] for i in range(n)]  # the last second before the end
        out.append({**ro, "durations": durations, "ends": ends, "end_speed": end_speed, "arrive": arrive,
                    "centroid": np.array(cents[ckey]["summary"]["centroid"]), "query": cents[ckey]["summary"]["query"]})
    return out


def analyse(batches: list[dict], goal_radius: float, dt: float = 0.05) -> dict:
    d_all, v_all, phase_all = [], [], []
    windows = {"total": 0, "contain_arrival": 0, "after_arrival": 0}
    end_dist, end_speed, headings = [], [], []
    for b in batches:
        c, states = b["centroid"], b["states"].astype(np.float64)
        r, t = states.shape[:2]
        d = np.linalg.norm(states[..., :3] - c, axis=-1)
        v = np.linalg.norm(states[..., 3:6], axis=-1)
        dur = b["durations"][b["branch_ids"]]
        t_ref = b["start_times"][:, None] + np.arange(t)[None] * dt  # reference time of each sample
        phase = np.where(t_ref > dur[:, None], 2, np.where(t_ref > dur[:, None] - 1.5, 1, 0))  # cruise, brake, hover
        d_all.append(d.ravel()), v_all.append(v.ravel()), phase_all.append(phase.ravel())
        windows["total"] += r
        windows["contain_arrival"] += int(np.sum((b["start_times"] <= dur) & (b["start_times"] + t * dt > dur)))
        windows["after_arrival"] += int(np.sum(b["start_times"] > dur))
        end_dist += np.linalg.norm(b["ends"] - c, axis=1).tolist()
        end_speed += b["end_speed"].tolist()
        root_dir = b["ends"][0, :2] - c[:2]
        for vel in b["arrive"]:
            vm = vel[:, :2].mean(axis=0)
            if np.linalg.norm(vm) > 1e-6:  # the heading of travel, against the direction root -> object
                cosang = float(vm @ -root_dir / (np.linalg.norm(vm) * np.linalg.norm(root_dir)))
                headings.append(float(np.degrees(np.arccos(np.clip(cosang, -1, 1)))))
    d, v, phase = map(np.concatenate, (d_all, v_all, phase_all))
    n = len(d)
    inside = d <= goal_radius

    def frac(mask: np.ndarray) -> float:
        return round(float(mask.sum()) / n, 4)

    bands = [(0.0, goal_radius), (goal_radius, 3.0), (3.0, 4.5), (4.5, 6.0), (6.0, np.inf)]
    by_band = {}
    for lo, hi in bands:
        m = (d >= lo) & (d < hi)
        if m.any():
            by_band[f"{lo:.1f}-{hi:.1f} m"] = {"share": frac(m), "median_speed": round(float(np.median(v[m])), 3),
                                               "slow_lt_0.3": round(float(np.mean(v[m] < 0.3)), 3)}
    return {
        "samples": n, "windows": windows,
        "reference_end": {"distance_to_centroid_m": [round(min(end_dist), 3), round(max(end_dist), 3)],
                          "max_speed_mps": float(max(end_speed)), "goal_radius_m": goal_radius},
        "share_within_goal_radius": frac(inside),
        "share_within_goal_radius_and_slower_than_0.3": frac(inside & (v < 0.3)),
        "share_within_goal_radius_and_slower_than_0.1": frac(inside & (v < 0.1)),
        "share_braking_last_1.5s": frac(phase == 1), "share_hover_past_end": frac(phase == 2),
        "share_hover_past_end_within_goal": frac((phase == 2) & inside),
        "speed_by_distance_band": by_band,
        "arrival_heading_deg_vs_root_to_object": {"n": len(headings), "min": round(min(headings), 1),
                                                  "median": round(float(np.median(headings)), 1),
                                                  "max": round(max(headings), 1)} if headings else None,
    }, d, v


def plot(d: np.ndarray, v: np.ndarray, goal_radius: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    from matplotlib.colors import LogNorm

    _, _, _, img = ax[0].hist2d(d, v, bins=[60, 40], range=[[0, max(8.0, float(np.percentile(d, 99)))], [0, 2.0]],
                                cmap="viridis", cmin=1, norm=LogNorm())
    fig.colorbar(img, ax=ax[0], label="samples")
    ax[0].axvline(goal_radius, color="k", ls="--")
    ax[0].set(xlabel="distance to the object centroid (m)", ylabel="speed (m/s)", title="expert samples: speed vs distance")
    ax[1].hist(d, bins=60, range=(0, 10), label="all samples")
    ax[1].hist(d[v < 0.3], bins=60, range=(0, 10), label="speed < 0.3 m/s")
    ax[1].axvline(goal_radius, color="k", ls="--", label="goal radius")
    ax[1].set(xlabel="distance to the object centroid (m)", ylabel="samples")
    ax[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--artifacts", type=Path, required=True)
    ap.add_argument("--goal-radius", type=float, default=2.0, help="sim.goal_radius (m)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/flight_stopping_data"))
    args = ap.parse_args(argv)
    batches = load(args.artifacts / "cache")
    if not batches:
        print(f"no rollouts under {args.artifacts / 'cache'}; run `singer generate paths.artifacts={args.artifacts}`")
        return 2
    report, d, v = analyse(batches, args.goal_radius)
    report["loadavg"] = os.getloadavg()
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "stopping.json").write_text(json.dumps(report, indent=1))
    plot(d, v, args.goal_radius, args.out / "stopping.png")
    print(json.dumps(report, indent=1))
    print(f"wrote {args.out / 'stopping.json'} and {args.out / 'stopping.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
