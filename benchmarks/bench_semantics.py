"""Paraphrase benchmark: do everyday phrasings of a shipped label find that object, and do must-fail queries fail?

    python -m benchmarks.bench_semantics                 # MiniLM (and CLIP when its weights folder exists)
    python -m benchmarks.bench_semantics --sweep         # where each number of conf/semantics/minilm.yaml works
    python -m benchmarks.bench_semantics --encoder clip --weights models/clipseg-rd64-refined
    singer bench semantics                               # the suite (benchmarks/suite.py)

Cases come from tests/data/paraphrases.yaml (written before the rule's numbers were chosen). Figures, per
half (the tune scenes the numbers were chosen on, the held-out scenes) and in all:

- located right / wrong / failed: share of (scene, query, label) pairs whose query locates the labelled
  object, another object, or nothing;
- must-fail failing: share of must-fail queries that raise a one-line QueryError naming >= 2 of the scene's
  labels (the nearest or the tied ones);
- mask IoU: the semantic field of the paraphrase and of the exact label rendered along the same short flight
  around the object, each frame scaled by the running-max normaliser the policy sees; mask = normalised
  score >= 0.5 (and >= baseline.mask_threshold); IoU over all frames' pixels. Given for the configured
  heatmap and for heatmap=query (the field of the query text itself) to show what anchoring buys.

Rows "ours" (conf/semantics as configured), "no_lexicon" (the same with semantics.lexicon=none: the encoder's
cosines alone, the rule as it was before the WordNet lexicon) and "reference": the rule before issue 16 (one
absolute cosine threshold 0.55, label-level negative suppression, candidates within 0.05 of the best pooled
into clusters), run on the same cases.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np
import torch
import yaml

from singer_core.errors import QueryError, SingerError
from singer_core.threads import torch_threads

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "tests" / "data" / "paraphrases.yaml"
HALVES = ("tune", "held_out", "all")


# --- cases ------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Case:
    """scene, query; label: the object it must locate (None: must fail); kind: synonym | ... or the why of a
    must-fail case; half: "tune" or "held_out"."""

    scene: str
    query: str
    label: str | None
    kind: str
    half: str


def load_cases(path: Path = CASES) -> list[Case]:
    """Located and must-fail cases of the benchmark file, each tagged with its half."""
    d = yaml.safe_load(Path(path).read_text())
    tune = set(d["tune_scenes"])
    half = lambda s: "tune" if s in tune else "held_out"  # noqa: E731
    located = [Case(c["scene"], c["query"], c["label"], c["kind"], half(c["scene"])) for c in d["located"]]
    return located + [Case(c["scene"], c["query"], None, c["why"], half(c["scene"])) for c in d["must_fail"]]


# --- the rule before issue 16 (the reference) -------------------------------------------------------
def threshold_rule(scene, query: str, encoder, label_emb: np.ndarray, threshold: float = 0.55,
                   relative_margin: float = 0.05, negative_margin: float = 0.05,
                   negatives: tuple[str, ...] = ("wall", "floor", "ceiling", "window", "ground", "sky")) -> str | None:
    """Label of the best-scored object the old rule located, or None where it raised "matches nothing".

    Gaussians with cosine >= threshold, beating their label's closest negative prompt by negative_margin and
    within relative_margin of the best survivor were clustered; the cluster of largest total cosine won.
    """
    from singer_core.semantics import cluster_points

    q = encoder.encode([query])[0]
    obj_sim = label_emb @ q
    sim = obj_sim[scene.object_ids]
    obj_neg = (label_emb @ encoder.encode(list(negatives)).T).max(axis=1)
    keep = (sim >= threshold) & (sim > obj_neg[scene.object_ids] + negative_margin)
    if not keep.any():
        return None
    keep &= sim >= sim[keep].max() - relative_margin
    idx = np.flatnonzero(keep)
    comp = cluster_points(scene.means[idx], 0.3)
    nc = int(comp.max()) + 1
    size, total = np.bincount(comp, minlength=nc), np.bincount(comp, weights=sim[idx].astype(np.float64), minlength=nc)
    valid = np.flatnonzero(size >= 5)
    if len(valid) == 0:
        return None
    best = max(valid.tolist(), key=lambda c: round(float(total[c]), 6))
    ids = np.unique(scene.object_ids[idx[comp == best]])
    return scene.objects[int(max(ids, key=lambda i: obj_sim[i]))].label


# --- outcomes ---------------------------------------------------------------------------------------
def clear_failure(message: str, labels: list[str]) -> bool:
    """One line that names at least two of the scene's labels (the nearest or the tied ones)."""
    return "\n" not in message and sum(f"{lab} " in message or f"'{lab}'" in message for lab in set(labels)) >= 2


def outcome(case: Case, got: str | None, error: str = "", labels: list[str] | None = None) -> str:
    """right | wrong | failed for a located case; failed_clearly | failed_unclear | located for a must-fail one."""
    if case.label is not None:
        return "failed" if got is None else "right" if got == case.label else "wrong"
    if got is not None:
        return "located"
    return "failed_clearly" if labels is None or clear_failure(error, labels) else "failed_unclear"


def rates(cases: list[Case], outcomes: list[str]) -> dict:
    """Per half: located right / wrong / failed and must-fail failing with a clear line, as shares (and counts)."""
    out = {}
    for half in HALVES:
        pick = [(c, o) for c, o in zip(cases, outcomes) if half == "all" or c.half == half]
        loc = [o for c, o in pick if c.label is not None]
        mf = [o for c, o in pick if c.label is None]
        share = lambda xs, v: sum(x == v for x in xs) / max(len(xs), 1)  # noqa: E731
        out[half] = {"pairs": len(loc), "right": share(loc, "right"), "wrong": share(loc, "wrong"),
                     "failed": share(loc, "failed"), "must_fail": len(mf),
                     "must_fail_failing": share(mf, "failed_clearly"), "must_fail_unclear": share(mf, "failed_unclear")}
    return out


# --- scenes -----------------------------------------------------------------------------------------
def load_world(encoder_name: str, overrides: list[str], scenes: list[str]) -> dict:
    """Typed config (semantics=<encoder_name> + overrides) and every scene the cases use, built or from the cache."""
    from flows.config import load_config
    from flows.scenes import get_scene

    cfg = load_config([f"semantics={encoder_name}", *overrides])
    world = {"cfg": cfg, "scenes": {}}
    for name in scenes:
        spec = load_config([f"scene={name}", f"semantics={encoder_name}", *overrides]).scene
        world["scenes"][name] = get_scene(spec, Path(cfg.paths.artifacts))
    return world


def _flight(scene, target: np.ndarray, camera, n: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Up to n body poses (positions [n, 3], xyzw quats [n, 4]) 2.5-4 m around target, at the target's height
    clipped into the bounds, facing it, in free space (0.3 m from solid Gaussians): a short inspection flight."""
    from scipy.spatial import cKDTree

    from singer_core.geometry import quat_from_euler

    tree = cKDTree(scene.opaque_points(0.5))
    lo, hi = np.asarray(scene.bounds_min, float), np.asarray(scene.bounds_max, float)
    z = float(np.clip(target[2], lo[2] + 0.3, hi[2] - 0.3))
    pos = []
    for r in (3.0, 2.5, 4.0):
        for a in np.linspace(0.0, 2 * np.pi, 12, endpoint=False):
            p = np.array([target[0] + r * np.cos(a), target[1] + r * np.sin(a), z])
            if np.all(p > lo) and np.all(p < hi) and tree.query(p)[0] >= 0.3:
                pos.append(p)
    pos = np.array(pos[:n]) if pos else np.array([[*(0.5 * (lo[:2] + hi[:2])), z]])
    yaw = np.arctan2(target[1] - pos[:, 1], target[0] - pos[:, 0])
    return pos, quat_from_euler(np.zeros(len(pos)), np.zeros(len(pos)), yaw)


def heatmap_ious(scene, camera, renderer, normalizer, channels: np.ndarray, target: np.ndarray,
                 cut: tuple[float, ...]) -> np.ndarray:
    """channels: [N, C] per-Gaussian scores, column 0 the exact label's. Renders the C fields along `_flight`
    (renderer: the scene's, at the policy camera), normalises each frame against its running max, and returns
    [C - 1, len(cut)] mask IoUs of columns 1.. against column 0 (1.0 when both masks are empty)."""
    pos, quat = _flight(scene, target, camera)
    out = renderer.render(torch.as_tensor(camera.world_from_camera(pos, quat), dtype=torch.float32),
                          torch.as_tensor(channels, dtype=torch.float32))
    frames = out.channels.cpu().numpy()  # [B, H, W, C]
    c = frames.shape[-1]
    state = normalizer.initialize_state(c)  # one running-max state per field, over the flight
    norm = np.empty_like(frames)
    for k in range(len(frames)):
        state, y = normalizer.normalize(state, np.moveaxis(frames[k], -1, 0))
        norm[k] = np.moveaxis(y, 0, -1)
    ious = np.ones((c - 1, len(cut)))
    for j, t in enumerate(cut):
        ref = norm[..., 0] >= t
        for i in range(1, c):
            m = norm[..., i] >= t
            union = (ref | m).sum()
            ious[i - 1, j] = (ref & m).sum() / union if union else 1.0
    return ious


# --- one encoder over all cases -----------------------------------------------------------------------
def run_encoder(world: dict, cases: list[Case], encoder, iou: bool = True) -> dict:
    """Outcomes of the configured rule, of the same rule without the lexicon (``semantics.lexicon=none``) and of
    the reference rule on every case, label-level features for `sweep`, and the heatmap IoUs of the pairs the
    configured rule located right."""
    from singer_core.render import make_renderer
    from singer_core.semantics import label_cosines, label_embeddings, locate, query_embedding, query_scores

    cfg = world["cfg"]
    params = cfg.semantics
    bare = dataclasses.replace(params, lexicon="none")
    as_query = dataclasses.replace(params, heatmap="query")
    norm = cfg.perception.normalizer_obj()
    cut = (0.5, float(cfg.baseline.mask_threshold))
    emb = {name: label_embeddings(sc, encoder) for name, sc in world["scenes"].items()}
    renderers: dict = {}
    ours, plain, ref, rows, ious = [], [], [], [], []
    for case in cases:
        sc, e = world["scenes"][case.scene], emb[case.scene]
        labels = sorted(set(sc.labels))
        try:
            loc = locate(sc, case.query, encoder, params, label_emb=e)
            got, err = loc.label, ""
        except QueryError as ex:
            loc, got, err = None, None, str(ex)
        ours.append(outcome(case, got, err, labels))
        try:
            got_bare, err_bare = locate(sc, case.query, encoder, bare, label_emb=e).label, ""
        except QueryError as ex:
            got_bare, err_bare = None, str(ex)
        plain.append(outcome(case, got_bare, err_bare, labels))
        ref.append(outcome(case, threshold_rule(sc, case.query, encoder, e)))
        cands, cos, neg = label_cosines(sc, case.query, encoder, params, e)
        rows.append({"case": case, "labels": cands, "cos": cos, "neg": neg})
        if iou and loc is not None and got == case.label:
            qe, le = query_embedding(encoder, case.query, params), query_embedding(encoder, case.label, params)
            ch = np.stack([query_scores(sc, e, le, params, label=case.label),
                           query_scores(sc, e, qe, params, label=loc.label),
                           query_scores(sc, e, qe, as_query)], axis=1)
            if case.scene not in renderers:
                renderers[case.scene] = make_renderer(sc, cfg.camera, cfg.render, "cpu")
            ious.append((case.half, heatmap_ious(sc, cfg.camera, renderers[case.scene], norm, ch, loc.centroid, cut)))
    out = {"encoder": encoder.name, "ours": rates(cases, ours), "no_lexicon": rates(cases, plain),
           "reference": rates(cases, ref),
           "outcomes": [{"scene": c.scene, "query": c.query, "label": c.label, "kind": c.kind, "half": c.half, "ours": o,
                         "no_lexicon": p, "reference": r} for c, o, p, r in zip(cases, ours, plain, ref)],
           "_rows": rows}
    if ious:
        a = np.stack([x for _, x in ious])  # [pairs, 2 fields, cuts]
        out["mask_iou"] = {}
        for half in HALVES:
            rows_h = [k for k, (h, _) in enumerate(ious) if half == "all" or h == half]
            for i, mode in enumerate((params.heatmap, "query")):
                for j, t in enumerate(cut):
                    v = a[rows_h, i, j]
                    out["mask_iou"][f"{half}: heatmap={mode}, mask >= {t:g}"] = {
                        "mean": float(v.mean()), "min": float(v.min()), "pairs": len(v)}
    return out


# --- sweep: where each number works, on the tune half -----------------------------------------------
def _decide_rates(rows: list[dict], params) -> dict:
    from singer_core.semantics import decide

    cases, outs = [], []
    for r in rows:
        c = r["case"]
        try:
            got, err = decide(c.query, c.scene, r["labels"], r["cos"], r["neg"], params).label, ""
        except QueryError as ex:
            got, err = None, str(ex)
        cases.append(c)
        outs.append(outcome(c, got, err, r["labels"]))
    return rates(cases, outs)


SWEEP = {"threshold": np.round(np.arange(0.30, 0.62, 0.02), 2), "margin": np.round(np.arange(0.0, 0.16, 0.01), 2),
         "negative_margin": np.round(np.arange(-0.20, 0.25, 0.05), 2)}


def sweep(rows: list[dict], params, half: str = "tune") -> dict:
    """For each of threshold, margin and negative_margin (the others at their configured values): the values
    at which must-fail queries all fail, at most 3% locate a wrong object, and the located-right share there."""
    out = {}
    for key, values in SWEEP.items():
        table = []
        for v in values:
            r = _decide_rates(rows, dataclasses.replace(params, **{key: float(v)}))[half]
            table.append({"value": float(v), "right": r["right"], "wrong": r["wrong"], "must_fail_failing": r["must_fail_failing"],
                          "ok": r["must_fail_failing"] == 1.0 and r["wrong"] <= 0.03})
        ok = [t for t in table if t["ok"]]
        best = max((t["right"] for t in ok), default=None)
        span = [t["value"] for t in ok if t["right"] == best]
        out[key] = {"configured": float(getattr(params, key)), "table": table,
                    "best_right": best, "best_range": [min(span), max(span)] if span else None}
    return out


# --- the whole benchmark ------------------------------------------------------------------------------
def run(encoders: tuple[str, ...] = ("minilm", "clip"), weights: str | None = None, iou: bool = True,
        do_sweep: bool = False, cases_path: Path = CASES, threads: int | None = 1) -> dict:
    """Every requested encoder that can load; one that cannot (no CLIP weights here) is listed with its reason.

    threads: torch CPU threads while encoding and rendering (1: one string or frame at a time gains nothing
    from more, and on a loaded box more threads made MiniLM 5x slower)."""
    with torch_threads(threads):
        return _run(encoders, weights, iou, do_sweep, cases_path)


def _run(encoders: tuple[str, ...], weights: str | None, iou: bool, do_sweep: bool, cases_path: Path) -> dict:
    from singer_core.semantics import make_encoder

    cases = load_cases(cases_path)
    scenes = sorted({c.scene for c in cases})
    result = {"cases": str(cases_path), "pairs": sum(c.label is not None for c in cases),
              "must_fail": sum(c.label is None for c in cases),
              "tune_scenes": sorted({c.scene for c in cases if c.half == "tune"}), "encoders": {}, "skipped": {}}
    for name in encoders:
        overrides = [f"semantics.model_dir={weights}"] if weights and name == "clip" else []
        try:
            world = load_world(name, overrides, scenes)
            encoder = make_encoder(world["cfg"].semantics, "cpu")
        except SingerError as e:
            result["skipped"][name] = str(e)
            continue
        print(f"[semantics] {name}: {len(cases)} cases over {len(scenes)} scenes", file=sys.stderr)
        r = run_encoder(world, cases, encoder, iou=iou)
        rows = r.pop("_rows")
        if do_sweep:
            r["sweep"] = sweep(rows, world["cfg"].semantics)
        r["params"] = {k: v for k, v in dataclasses.asdict(world["cfg"].semantics).items()
                       if k in ("threshold", "margin", "negative_margin", "lexicon", "lexicon_senses", "lexicon_candidates",
                                "colour_share", "synonym_match", "hypernym_match", "hypernym_discount", "heatmap",
                                "score_floor")}
        result["encoders"][name] = r
    return result


def _pct(x: float) -> str:
    return f"{100 * x:5.1f}%"


def format_report(result: dict) -> str:
    """A table per encoder: halves x (rule, reference), then IoUs, misses and (with --sweep) the ranges."""
    lines = [f"{result['pairs']} paraphrase pairs, {result['must_fail']} must-fail queries; tune half: "
             f"{', '.join(result['tune_scenes'])}"]
    for name, r in result["encoders"].items():
        lines.append(f"== encoder {name}  ({', '.join(f'{k}={v}' for k, v in r['params'].items())})")
        lines.append("  rule        half       right   wrong  failed  must-fail failing")
        for rule in ("ours", "no_lexicon", "reference"):
            for half in HALVES:
                x = r[rule][half]
                lines.append(f"  {rule:<10}  {half:<9} {_pct(x['right'])} {_pct(x['wrong'])} {_pct(x['failed'])}  "
                             f"{_pct(x['must_fail_failing'])}  ({x['pairs']} pairs, {x['must_fail']} must-fail)")
        for key, v in r.get("mask_iou", {}).items():
            lines.append(f"  mask IoU {key}: mean {v['mean']:.3f}, min {v['min']:.3f} over {v['pairs']} pairs")
        for o in r["outcomes"]:
            if o["ours"] not in ("right", "failed_clearly"):
                lines.append(f"  miss [{o['half']}] {o['scene']}: {o['query']!r} -> {o['ours']} (want {o['label'] or o['kind']})")
        for key, v in r.get("sweep", {}).items():
            lines.append(f"  sweep {key}: configured {v['configured']:g}; best right on the tune half "
                         f"{_pct(v['best_right']) if v['best_right'] is not None else 'none'} for {v['best_range']}")
    for name, why in result["skipped"].items():
        lines.append(f"== encoder {name}: skipped ({why})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--encoder", choices=("minilm", "clip", "both"), default="both")
    ap.add_argument("--weights", help="CLIPSeg checkpoint folder for the clip encoder (default: perception.clipseg.weights)")
    ap.add_argument("--sweep", action="store_true", help="report where threshold, margin and negative_margin work (tune half)")
    ap.add_argument("--no-iou", action="store_true", help="skip rendering the heatmaps")
    ap.add_argument("--cases", type=Path, default=CASES)
    ap.add_argument("--json", type=Path, help="also write the full result here")
    a = ap.parse_args(argv)
    encoders = ("minilm", "clip") if a.encoder == "both" else (a.encoder,)
    result = run(encoders, a.weights, iou=not a.no_iou, do_sweep=a.sweep, cases_path=a.cases)
    print(format_report(result))
    if a.json:
        a.json.write_text(json.dumps(result, indent=1, default=lambda x: None if isinstance(x, float) and math.isnan(x) else x))
    return 0


if __name__ == "__main__":
    sys.exit(main())
