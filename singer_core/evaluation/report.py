"""Evaluation report: metrics JSON, a markdown table, the outcome bar chart, trajectory plots and an MP4.

Figures use matplotlib's Agg backend (no display); the MP4 uses imageio with its ffmpeg plugin
(`imageio-ffmpeg`, H.264). Every writer creates its folder and returns the path it wrote.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np

from singer_core.errors import SingerError
from singer_core.evaluation.closed_loop import FAILURE_OUTCOMES, SUCCESS_OUTCOMES, TrialResult
from singer_core.evaluation.metrics import rate_from_json, summarize
from singer_core.scene.gaussian_scene import GaussianScene

OUTCOME_LABELS = {
    "goal": "reached goal region",
    "within_1m": "stopped <1 m short",
    "beyond_1m": "stopped >1 m short",
    "collision": "collision / left bounds",
    "not_in_view": "query not in view",
}
OUTCOME_COLORS = {"goal": "#2ca02c", "within_1m": "#98df8a", "beyond_1m": "#ffbb78",
                  "collision": "#d62728", "not_in_view": "#9467bd"}
_LINESTYLES = ("-", "--", ":", "-.")


class ReportError(SingerError):
    """A report file cannot be written (missing writer, unwritable folder, nothing to show)."""


def _prepare(path: str | Path) -> Path:
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ReportError(f"cannot create report folder {path.parent} ({e.strerror}); pass a writable --out") from e
    return path


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def slug(text: str) -> str:
    """'office chair' -> 'office_chair' (file names)."""
    return re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_") or "target"


# --- tables -------------------------------------------------------------------------------------------
def write_metrics_json(trials: Sequence[TrialResult], path: str | Path, extra: Mapping | None = None) -> Path:
    """{"summary": summarize(trials), "trials": [...], **extra} as indented JSON."""
    path = _prepare(path)
    doc = {"summary": summarize(trials), "trials": [t.to_json() for t in trials], **dict(extra or {})}
    path.write_text(json.dumps(doc, indent=2))
    return path


def markdown_table(summary: Mapping) -> str:
    """One row per split and controller: outcome rates and flags with Wilson 95 % intervals (percent)."""
    cols = [("goal", "outcomes"), ("within_1m", "outcomes"), ("beyond_1m", "outcomes"),
            ("collision", "outcomes"), ("not_in_view", "outcomes"), ("sub_metre", "flags"), ("ended_in_goal", "flags")]
    flag_labels = {"sub_metre": "sub-metre proximity", "ended_in_goal": "ended in goal region"}
    heads = ["split", "controller", "n"] + [OUTCOME_LABELS.get(k, flag_labels.get(k, k)) for k, _ in cols] \
        + ["median time to goal (s)", "median time in goal (s)", "median final speed (m/s)"]
    lines = ["| " + " | ".join(heads) + " |", "|" + "|".join(["---"] * len(heads)) + "|"]
    for split, by_ctrl in summary.items():
        for ctrl, m in by_ctrl.items():
            ttg = m["time_to_goal_median_s"]
            tig, speed = m.get("time_in_goal_median_s"), m.get("final_speed_median_mps")  # absent in older metrics
            cells = [split, ctrl, str(m["n"])] + [rate_from_json(m[group][k]).fmt() if k in m[group] else "–"
                                                  for k, group in cols] \
                + ["–" if ttg is None else f"{ttg:.1f} (n={m['time_to_goal_n']})",
                   "–" if tig is None else f"{tig:.1f}", "–" if speed is None else f"{speed:.2f}"]
            lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines.append("Rates in percent with Wilson 95 % intervals. Outcomes partition the trials: collision first, then "
                 "reached the goal region (<= sim.goal_radius), then query not in view at the end, then stopped "
                 "short of the goal region by less / more than sim.near_radius. Time in goal: over the trials that reached it.")
    return "\n".join(lines) + "\n"


def write_markdown(summary: Mapping, path: str | Path, title: str = "Closed-loop evaluation") -> Path:
    path = _prepare(path)
    path.write_text(f"# {title}\n\n" + markdown_table(summary))
    return path


# --- figures ------------------------------------------------------------------------------------------
def plot_outcomes(summary: Mapping, path: str | Path) -> Path:
    """Stacked bars per split and controller: successes above zero, failure causes below (as in SINGER),
    with the Wilson 95 % interval of the goal rate as a whisker."""
    plt = _pyplot()
    from matplotlib.transforms import blended_transform_factory

    path = _prepare(path)
    splits = list(summary)
    ctrls = list(dict.fromkeys(c for s in splits for c in summary[s]))
    width = 0.8 / len(ctrls)
    fig, ax = plt.subplots(figsize=(max(4.0, 1.0 + 1.1 * len(splits) * len(ctrls)) + 2.4, 4.4))
    ticks, tick_labels = [], []
    for j, ctrl in enumerate(ctrls):
        xs = np.arange(len(splits)) + (j - (len(ctrls) - 1) / 2) * width
        up, down = np.zeros(len(splits)), np.zeros(len(splits))
        for group, sign in ((SUCCESS_OUTCOMES, 1.0), (FAILURE_OUTCOMES, -1.0)):
            for o in group:
                vals = 100 * np.array([summary[s][ctrl]["outcomes"][o]["rate"] if ctrl in summary[s] else 0.0
                                       for s in splits])
                base = up if sign > 0 else down
                ax.bar(xs, sign * vals, width * 0.9, bottom=sign * base, color=OUTCOME_COLORS[o],
                       edgecolor="white", linewidth=0.5, label=OUTCOME_LABELS[o] if j == 0 else None)
                base += vals
        for x, s in zip(xs, splits):
            if ctrl in summary[s]:
                g = summary[s][ctrl]["outcomes"]["goal"]
                ax.errorbar([x], [100 * g["rate"]], yerr=[[100 * (g["rate"] - g["ci95"][0])],
                                                          [100 * (g["ci95"][1] - g["rate"])]],
                            fmt="none", ecolor="black", capsize=3, linewidth=0.8)
        ticks += list(xs)
        tick_labels += [ctrl] * len(splits)
    ax.axhline(0, color="black", linewidth=0.8)
    ax.set_xticks(ticks, tick_labels, fontsize=8)
    below = blended_transform_factory(ax.transData, ax.transAxes)
    for i, s in enumerate(splits):
        ax.text(i, -0.1, s.upper(), transform=below, ha="center", va="top", fontsize=10, fontweight="bold")
    ax.set_ylabel("trials (%): successes up, failures down")
    ax.set_ylim(-105, 105)
    ax.set_yticks(np.arange(-100, 101, 25), [f"{abs(v)}" for v in range(-100, 101, 25)])
    ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5), framealpha=0.9)
    ax.set_title("Closed-loop outcomes (whiskers: goal rate, Wilson 95 %)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_trajectories(scene: GaussianScene, trials: Sequence[TrialResult], path: str | Path,
                      goal_radius: float = 2.0, max_points: int = 30000) -> Path:
    """Top-down view (x up, y right, as seen from above with z down) of one scene: Gaussian means of the
    furniture and walls (floor and ceiling dropped) in their colours, the target and its goal circle,
    starts, and each trial's path coloured by outcome (line style per controller). goal_radius: m
    (sim.goal_radius), drawn as a dashed circle."""
    if not trials:
        raise ReportError(f"no trials to plot for scene '{scene.name}'")
    plt = _pyplot()
    path = _prepare(path)
    z = scene.means[:, 2]
    keep = np.flatnonzero((z < -0.03) & (z > scene.bounds_min[2] - 0.05))
    if len(keep) > max_points:
        keep = np.random.default_rng(0).choice(keep, max_points, replace=False)
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.scatter(scene.means[keep, 1], scene.means[keep, 0], s=1.0, c=scene.rgb()[keep], alpha=0.6, linewidths=0)
    ctrls = list(dict.fromkeys(t.controller for t in trials))
    for t in trials:
        p = t.positions
        ax.plot(p[:, 1], p[:, 0], _LINESTYLES[ctrls.index(t.controller) % len(_LINESTYLES)],
                color=OUTCOME_COLORS[t.outcome], linewidth=1.2, alpha=0.9)
        ax.plot(p[0, 1], p[0, 0], "o", color="black", markersize=3)
        ax.plot(p[-1, 1], p[-1, 0], "x", color=OUTCOME_COLORS[t.outcome], markersize=5)
    for target in {tuple(np.round(t.target, 3)) for t in trials}:
        ax.plot(target[1], target[0], "*", color="gold", markeredgecolor="black", markersize=14)
        ax.add_patch(plt.Circle((target[1], target[0]), goal_radius, fill=False, linestyle="--", color="gold"))
    handles = [plt.Line2D([], [], color=OUTCOME_COLORS[o], label=OUTCOME_LABELS[o]) for o in OUTCOME_COLORS]
    handles += [plt.Line2D([], [], color="grey", linestyle=_LINESTYLES[i % len(_LINESTYLES)], label=c)
                for i, c in enumerate(ctrls)]
    ax.legend(handles=handles, fontsize=7, loc="upper right", framealpha=0.9)
    ax.set_xlim(scene.bounds_min[1] - 0.6, scene.bounds_max[1] + 0.6)
    ax.set_ylim(scene.bounds_min[0] - 0.6, scene.bounds_max[0] + 0.6)
    ax.set_aspect("equal")
    ax.set_xlabel("y (m, east)")
    ax.set_ylabel("x (m, north)")
    queries = ", ".join(dict.fromkeys(f"'{t.query}'" for t in trials))
    ax.set_title(f"{scene.name}: {queries} ({len(trials)} trials)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# --- video --------------------------------------------------------------------------------------------
def _round16(v: float) -> int:
    return max(16, int(math.ceil(v / 16.0)) * 16)


def compose_frames(trial: TrialResult, fps: float = 20.0, min_width: int = 1024) -> list[np.ndarray]:
    """Side-by-side [RGB | heatmap] frames of one recorded trial, upscaled (nearest) to a width the
    codec accepts (multiples of 16), with the controller, query, time and distance written on top."""
    if trial.video_rgb is None or trial.video_heatmap is None:
        raise ReportError(f"trial {trial.trial} of '{trial.controller}' kept no frames; raise eval.video_trials")
    t_len, h, w = trial.video_rgb.shape[:3]
    scale = max(1.0, min_width / (2 * w))
    out_w, out_h = _round16(w * scale), _round16(h * scale)
    frames = []
    for k in range(t_len):
        pair = [cv2.resize(img, (out_w, out_h), interpolation=cv2.INTER_NEAREST)
                for img in (trial.video_rgb[k], trial.video_heatmap[k])]
        frame = np.ascontiguousarray(np.concatenate(pair, axis=1))
        d = trial.distance[min(k, len(trial.distance) - 1)]
        text = f"{trial.controller} | {trial.query} | t={k / fps:.1f}s d={d:.1f}m"
        cv2.putText(frame, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
        frames.append(frame)
    return frames


def write_video(trials: Sequence[TrialResult], path: str | Path, fps: float = 20.0) -> Path:
    """MP4 (H.264) of the recorded trials one after another, RGB and heatmap side by side."""
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (the ffmpeg plugin imageio needs for MP4)
    except ImportError as e:
        raise ReportError(f"writing MP4 needs imageio and imageio-ffmpeg ({e}); `pip install imageio imageio-ffmpeg` "
                          f"or set eval.video_trials=0") from e
    recorded = [t for t in trials if t.video_rgb is not None and len(t.video_rgb)]
    if not recorded:
        raise ReportError("no trial kept video frames; set eval.video_trials >= 1")
    path = _prepare(path)
    try:
        writer = imageio.get_writer(str(path), fps=fps, codec="libx264", macro_block_size=16, quality=7)
        try:
            for t in recorded:
                for frame in compose_frames(t, fps):
                    writer.append_data(frame)
        finally:
            writer.close()
    except (OSError, RuntimeError) as e:
        raise ReportError(f"ffmpeg could not write {path} ({e}); check imageio-ffmpeg or set eval.video_trials=0") \
            from e
    return path


# --- everything ---------------------------------------------------------------------------------------
def write_report(trials: Sequence[TrialResult], out: str | Path, scenes: Mapping[str, GaussianScene] | None = None,
                 fps: float = 20.0, goal_radius: float = 2.0, extra: Mapping | None = None) -> dict[str, list[str]]:
    """metrics.json, report.md, outcomes.png, one trajectories_<split>_<scene>_<query>.png per target
    (when its scene is given) and rollouts.mp4 (when frames were kept) under ``out``."""
    out = Path(out)
    summary = summarize(trials)
    files: dict[str, list[str]] = {"json": [str(write_metrics_json(trials, out / "metrics.json", extra))],
                                   "markdown": [str(write_markdown(summary, out / "report.md"))],
                                   "bars": [str(plot_outcomes(summary, out / "outcomes.png"))], "trajectories": []}
    groups: dict[tuple[str, str, str], list[TrialResult]] = {}
    for t in trials:
        groups.setdefault((t.split, t.scene, t.query), []).append(t)
    for (split, scene_name, query), ts in groups.items():
        if scenes and scene_name in scenes:
            name = f"trajectories_{slug(split)}_{slug(scene_name)}_{slug(query)}.png"
            files["trajectories"].append(str(plot_trajectories(scenes[scene_name], ts, out / name, goal_radius)))
    if any(t.video_rgb is not None for t in trials):
        files["video"] = [str(write_video(trials, out / "rollouts.mp4", fps))]
    return files
