"""How the rungs arrive at the goal, read from evaluations that ran (one or more artifacts roots, e.g. training seeds).

    python benchmarks/flight_arrival.py ROOT [ROOT ...] [--goal-radius 2.0] [--json out.json] [--all]

For every trial of the splits of the newest report under ROOT/cache (the `evaluate` record last written; --all:
every `evaluate_split` record there, e.g. of a root that several configs evaluated) that came within the goal radius
(the trials' own `distance` trace), split by rung and by what followed (held: the outcome is "goal"; failed: it
collided or left the bounds after entering), it reports
- the speed at the first step inside the region, the highest speed after it and the closest approach;
- the seconds from entry to the trial's end, and the share of trials that ran into the timeout instead of
  hovering still (`eval.still_*`);
and, for trials that entered, the median speed in distance bands on the approach (up to one second past entry).
Why: a policy that reaches the region and then crashes either arrives too fast to stop in time, or stops and drifts;
the two need different fixes, and these figures tell them apart.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path

import numpy as np

BANDS = (1.5, 2.0, 2.25, 2.5, 3.0, 3.5, 4.0)  # m from the centroid


def split_folders(root: Path, every: bool) -> list[Path]:
    """The evaluate_split outputs of the newest report under root/cache (every one with `every`)."""
    cache = root / "cache"
    if every:
        return sorted((cache / "evaluate_split").glob("*/"))
    reports = sorted((cache / "evaluate").glob("*/stage.json"), key=lambda p: p.stat().st_mtime)
    if not reports:
        return []
    ups = json.loads(reports[-1].read_text())["upstream"]
    return [cache / "evaluate_split" / k for role, k in sorted(ups.items()) if role.startswith("split:")]


def trials(root: Path, every: bool = False):
    """(record, trial dict, distance [T+1], speed [T+1]) of every trial of the report's splits under root/cache."""
    for folder in split_folders(root, every):
        if not (folder / "trials.json").is_file():
            continue
        rows = json.loads((folder / "trials.json").read_text())
        with np.load(folder / "trials.npz") as z:
            for i, t in enumerate(rows):
                dist, states = z[f"{i}/distance"], z[f"{i}/states"]
                yield folder.name, t, dist, np.linalg.norm(states[:, 3:6], axis=1)


def summarise(roots: list[Path], goal_radius: float, dt: float, every: bool = False) -> dict:
    entries: dict[tuple[str, str], list[tuple[float, ...]]] = collections.defaultdict(list)
    bands: dict[tuple[str, str], dict[int, list[float]]] = collections.defaultdict(lambda: collections.defaultdict(list))
    steps_max = 0
    for root in roots:
        for _, t, dist, speed in trials(root, every):
            inside = np.flatnonzero(dist < goal_radius)
            if not len(inside):
                continue
            e = int(inside[0])
            key = (t["controller"], "failed" if t["outcome"] == "collision" else "held")
            steps_max = max(steps_max, len(dist))
            entries[key].append((speed[e], speed[e:].max(), dist[e:].min(), (len(dist) - 1 - e) * dt,
                                 float(t["end_reason"] == "timeout")))
            for j in range(min(e + int(round(1.0 / dt)), len(dist))):
                b = int(np.searchsorted(BANDS, dist[j]))
                if 0 < b < len(BANDS):
                    bands[key][b].append(float(speed[j]))
    out = {}
    for key in sorted(entries):
        a = np.asarray(entries[key], float)
        med = np.median(a[:, :4], axis=0)
        out["/".join(key)] = {
            "trials": len(a), "entry_speed": round(med[0], 2), "max_speed_after": round(med[1], 2),
            "closest_m": round(med[2], 2), "s_after_entry": round(med[3], 1),
            "timeout_share": round(float(a[:, 4].mean()), 2),
            "approach_speed": {f"{BANDS[b - 1]}-{BANDS[b]} m": round(float(np.median(v)), 2)
                               for b, v in sorted(bands[key].items())},
        }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("roots", nargs="+", type=Path, help="artifacts roots with evaluations (paths.artifacts)")
    ap.add_argument("--goal-radius", type=float, default=2.0, help="m; sim.goal_radius of the runs")
    ap.add_argument("--dt", type=float, default=0.05, help="s per control step (1 / drone.control_hz)")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    ap.add_argument("--all", action="store_true", help="every evaluate_split record, not only the newest report's")
    args = ap.parse_args(argv)
    missing = [str(r) for r in args.roots if not (r / "cache" / "evaluate_split").is_dir()]
    if missing:
        print(f"flight_arrival: no evaluations under {', '.join(missing)} (cache/evaluate_split); pass the "
              f"paths.artifacts of runs that evaluated", file=sys.stderr)
        return 2
    figs = summarise(args.roots, args.goal_radius, args.dt, args.all)
    print(f"{'rung/after entry':<24} {'n':>4} {'entry v':>8} {'max v':>6} {'closest':>8} {'s after':>8} {'timeout':>8}")
    for k, f in figs.items():
        print(f"{k:<24} {f['trials']:>4} {f['entry_speed']:>8.2f} {f['max_speed_after']:>6.2f} {f['closest_m']:>8.2f} "
              f"{f['s_after_entry']:>8.1f} {f['timeout_share']:>8.0%}")
    print("median speed (m/s) on the approach, by distance from the centroid:")
    for k, f in figs.items():
        print(f"  {k:<22} " + "  ".join(f"{b}: {v:.2f}" for b, v in f["approach_speed"].items()))
    if args.json:
        args.json.write_text(json.dumps(figs, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
