"""The data-generation stages as plain functions over the content-addressed store.

Each stage has a key function (pure: config slice + upstream keys -> key) and a run function that
returns the stage record, computing only when the key is not in the store yet. The Prefect tasks
in `tasks/__init__.py` wrap these; a plain loop can call them directly (benchmarks compare both).
Everything heavy happens in `singer_core`; this layer only reads and writes artifacts.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from singer_core.control import MPCExpert, MPCParams
from singer_core.data import DatasetParams, ShardWriter, finalize_dataset
from singer_core.dynamics import DroneParams
from singer_core.errors import SingerError
from singer_core.perception.factory import make_backend, perceive_sequences, render_camera
from singer_core.perception.semantic_field import PerceptionParams
from singer_core.planning import RRTStar, RRTStarParams, TrajectoryParams, Tree, extract_branches, shape_trajectory
from singer_core.planning.trajectory import Trajectory
from singer_core.render import RenderParams, make_renderer
from singer_core.render.camera import CameraParams
from singer_core.scene import GaussianScene, build_scene
from singer_core.scene.spec import SceneSpec
from singer_core.semantics import SemanticsParams, label_embeddings, locate, make_encoder, query_scores
from singer_core.sim import SimParams, Simulator
from singer_core.sim.rollouts import RandomizationParams, RolloutParams, randomized_rollouts
from singer_core.threads import torch_threads
from tasks.store import StageStore, stage_key

# Bump a stage's version when its code changes what it writes: its key (and everything downstream) changes.
VERSIONS = {
    "scene": "1",
    "centroid": "1",
    "tree": "1",
    "trajectories": "1",
    "rollouts": "1",
    "perceive": "1",
    "shard": "2",  # 2: parts record their action bounds (checked again by `singer verify`)
    "dataset": "2",  # 2: SHA256SUMS of every file, per-part action bounds in the manifest
}


# CasADi builds its symbolic graphs with process-global state: two threads constructing or solving
# MPC problems at once crash the process (seen as a segfault in MPCExpert.__init__). Thread runners
# therefore fly one rollout batch at a time per process; Dask workers are processes and run in parallel.
_CASADI_LOCK = threading.Lock()


def stable_id(*parts: str) -> int:
    """A positive int32 id that depends only on the given names (stable across experiments)."""
    return int(hashlib.sha256("|".join(parts).encode()).hexdigest()[:7], 16)


def _drop(obj, *names: str) -> dict:
    d = dataclasses.asdict(obj)
    for n in names:
        d.pop(n, None)
    return d


# --- scene -------------------------------------------------------------------------------------
def scene_key(spec: SceneSpec) -> str:
    return stage_key("scene", VERSIONS["scene"], spec)


def run_scene(store: StageStore, spec: SceneSpec) -> dict:
    key = scene_key(spec)
    if store.done("scene", key):
        return store.record("scene", key)

    def write(tmp: Path) -> dict:
        scene = build_scene(spec)
        scene.save(tmp / "scene.npz")
        return {"name": scene.name, "gaussians": scene.num_gaussians, "labels": sorted(set(scene.labels))}

    return store.publish("scene", key, write, spec)


def load_scene(store: StageStore, key: str) -> GaussianScene:
    return GaussianScene.load(store.path("scene", key) / "scene.npz")


# --- centroid (per scene x query) ----------------------------------------------------------------
def centroid_key(scene: str, query: str, semantics: SemanticsParams) -> str:
    return stage_key("centroid", VERSIONS["centroid"], {"query": query, "semantics": semantics}, {"scene": scene})


def run_centroid(store: StageStore, scene: str, query: str, semantics: SemanticsParams, encoder=None) -> dict:
    key = centroid_key(scene, query, semantics)
    if store.done("centroid", key):
        return store.record("centroid", key)

    def write(tmp: Path) -> dict:
        sc = load_scene(store, scene)
        enc = encoder or make_encoder(semantics, "cpu")
        emb = label_embeddings(sc, enc)
        loc = locate(sc, query, enc, semantics, label_emb=emb)
        scores = query_scores(sc, emb, enc.encode([query])[0], semantics)
        np.save(tmp / "scores.npy", scores)
        info = {"query": query, "centroid": loc.centroid.tolist(), "points": int(len(loc.points)),
                "objects": [sc.objects[i].label for i in loc.object_ids]}
        (tmp / "centroid.json").write_text(json.dumps(info, indent=1))
        return info

    return store.publish("centroid", key, write, {"query": query, "semantics": semantics}, {"scene": scene})


def load_centroid(store: StageStore, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(centroid [3], per-Gaussian query scores [N])."""
    d = store.path("centroid", key)
    return np.array(json.loads((d / "centroid.json").read_text())["centroid"]), np.load(d / "scores.npy")


# --- tree -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TreeInputs:
    planner: RRTStarParams
    collision_min_opacity: float
    seed: int
    fanout: str  # "scene|query": the fan-out identity that seeds this tree


def _tree_slice(t: TreeInputs) -> dict:
    return {"planner": _drop(t.planner, "branches"), "collision_min_opacity": t.collision_min_opacity,
            "seed": t.seed, "fanout": t.fanout}


def tree_key(scene: str, centroid: str, t: TreeInputs) -> str:
    return stage_key("tree", VERSIONS["tree"], _tree_slice(t), {"scene": scene, "centroid": centroid})


def run_tree(store: StageStore, scene: str, centroid: str, t: TreeInputs) -> dict:
    up = {"scene": scene, "centroid": centroid}
    key = tree_key(scene, centroid, t)
    if store.done("tree", key):
        return store.record("tree", key)

    def write(tmp: Path) -> dict:
        sc = load_scene(store, scene)
        c, _ = load_centroid(store, centroid)
        rng = np.random.default_rng(np.random.SeedSequence(t.seed, spawn_key=(stable_id("tree", t.fanout),)))
        tree = RRTStar(t.planner).build(sc.opaque_points(t.collision_min_opacity), sc.bounds_min, sc.bounds_max, c, rng)
        tree.save(tmp / "tree.npz")
        return {"nodes": tree.num_nodes, "rewires": int(tree.rewires)}

    return store.publish("tree", key, write, _tree_slice(t), up)


# --- trajectories (per tree) ----------------------------------------------------------------------
@dataclass(frozen=True)
class TrajectoryInputs:
    planner: RRTStarParams  # only .branches is read
    trajectory: TrajectoryParams
    drone: DroneParams
    collision_min_opacity: float


def _traj_slice(t: TrajectoryInputs) -> dict:
    return {"branches": t.planner.branches, "trajectory": t.trajectory, "drone": t.drone,
            "collision_min_opacity": t.collision_min_opacity}


def trajectories_key(scene: str, centroid: str, tree: str, t: TrajectoryInputs) -> str:
    return stage_key("trajectories", VERSIONS["trajectories"], _traj_slice(t),
                     {"scene": scene, "centroid": centroid, "tree": tree})


_TRAJ_FIELDS = ("t", "position", "velocity", "acceleration", "yaw", "quat", "collective_acc", "body_rates", "arc_length")


def run_trajectories(store: StageStore, scene: str, centroid: str, tree: str, t: TrajectoryInputs) -> dict:
    up = {"scene": scene, "centroid": centroid, "tree": tree}
    key = trajectories_key(scene, centroid, tree, t)
    if store.done("trajectories", key):
        return store.record("trajectories", key)

    def write(tmp: Path) -> dict:
        sc = load_scene(store, scene)
        c, _ = load_centroid(store, centroid)
        tr = Tree.load(store.path("tree", tree) / "tree.npz")
        from scipy.spatial import cKDTree

        solid = cKDTree(sc.opaque_points(t.collision_min_opacity))
        trajs, dropped = [], 0
        for path in extract_branches(tr, t.planner.branches):
            traj = shape_trajectory(path, c, t.trajectory, t.drone)
            if solid.query(traj.position)[0].min() < t.drone.radius + t.trajectory.clearance_margin:
                dropped += 1  # the spline cut a corner the tree's straight edges did not
                continue
            trajs.append(traj)
        if not trajs:
            raise SingerError(
                f"no collision-free trajectory for tree {tree} (all {dropped} shaped branches pass within "
                f"{t.drone.radius + t.trajectory.clearance_margin:.2f} m of the scene); lower trajectory.v_max or raise planner.rho"
            )
        arrays = {f"{f}_{i}": getattr(tr_, f) for i, tr_ in enumerate(trajs) for f in _TRAJ_FIELDS}
        np.savez(tmp / "trajectories.npz", count=len(trajs), **arrays)
        return {"trajectories": len(trajs), "dropped_unsafe": dropped,
                "durations": [round(x.duration, 2) for x in trajs]}

    return store.publish("trajectories", key, write, _traj_slice(t), up)


def load_trajectories(store: StageStore, key: str, drone: DroneParams) -> list[Trajectory]:
    with np.load(store.path("trajectories", key) / "trajectories.npz") as z:
        n = int(z["count"])
        return [Trajectory(**{f: z[f"{f}_{i}"] for f in _TRAJ_FIELDS}, mass=drone.mass, k_th=drone.k_th)
                for i in range(n)]


# --- rollouts (per batch of branches) -------------------------------------------------------------
@dataclass(frozen=True)
class RolloutInputs:
    randomization: RandomizationParams
    expert: MPCParams
    drone: DroneParams
    sim: SimParams
    window_steps: int
    seed: int
    fanout: str


def _rollout_slice(r: RolloutInputs, branches: list[int]) -> dict:
    expert = _drop(r.expert, "codegen", "codegen_flags", "compiler", "cache_dir")  # how it is solved, not what
    return {"randomization": r.randomization, "expert": expert, "drone": r.drone, "sim": r.sim,
            "window_steps": r.window_steps, "seed": r.seed, "fanout": r.fanout, "branches": list(branches)}


def rollouts_key(scene: str, trajectories: str, r: RolloutInputs, branches: list[int]) -> str:
    return stage_key("rollouts", VERSIONS["rollouts"], _rollout_slice(r, branches),
                     {"scene": scene, "trajectories": trajectories})


def run_rollouts(store: StageStore, scene: str, trajectories: str, r: RolloutInputs, branches: list[int]) -> dict:
    up = {"scene": scene, "trajectories": trajectories}
    key = rollouts_key(scene, trajectories, r, branches)
    if store.done("rollouts", key):
        return store.record("rollouts", key)

    def write(tmp: Path) -> dict:
        sc = load_scene(store, scene)
        trajs = load_trajectories(store, trajectories, r.drone)
        chosen = [i for i in branches if i < len(trajs)]  # batches are planned over planner.branches.num_branches
        if not chosen:
            np.savez(tmp / "rollouts.npz", states=np.zeros((0, r.window_steps, 10), np.float32),
                     actions=np.zeros((0, r.window_steps, 4), np.float32), theta=np.zeros((0, 2), np.float32),
                     t=np.zeros(r.window_steps, np.float32), branch_ids=np.zeros(0, np.int32),
                     rollout_ids=np.zeros(0, np.int32), start_times=np.zeros(0))
            return {"attempted": 0, "kept": 0}
        cam = CameraParams(width=8, height=8, hfov_deg=90.0, near=0.05, far=100.0)  # metrics only; no rendering
        sim = Simulator(sc, r.drone, cam, r.sim)
        seed = np.random.SeedSequence(r.seed, spawn_key=(stable_id("rollouts", r.fanout),))
        with _CASADI_LOCK:
            expert = MPCExpert(r.expert, r.drone)
            batch = randomized_rollouts([trajs[i] for i in chosen], chosen, sim, expert, r.randomization,
                                        RolloutParams(r.window_steps, r.expert.max_tracking_error), seed)
        np.savez(tmp / "rollouts.npz", states=batch.states, actions=batch.actions, theta=batch.theta, t=batch.t,
                 branch_ids=batch.branch_ids, rollout_ids=batch.rollout_ids, start_times=batch.start_times)
        return batch.stats

    return store.publish("rollouts", key, write, _rollout_slice(r, branches), up)


# --- render + perceive (per rollout batch) --------------------------------------------------------
@dataclass(frozen=True)
class PerceiveInputs:
    """weights_digest / onnx_digest: content digests of the CLIPSeg checkpoint folder and of its ONNX export
    (engine=onnx), filled by `perceive_inputs`; the key follows them, not the folders' paths."""

    camera: CameraParams
    render: RenderParams
    perception: PerceptionParams
    weights_digest: str = ""
    onnx_digest: str = ""


def clipseg_onnx_path(perception: PerceptionParams, artifacts: str | Path) -> Path:
    """perception.clipseg.onnx, or <artifacts>/perception/clipseg.onnx when it is empty."""
    path = perception.clipseg.onnx if perception.clipseg else ""
    return Path(path) if path else Path(artifacts) / "perception" / "clipseg.onnx"


def perceive_inputs(camera: CameraParams, render: RenderParams, perception: PerceptionParams,
                    artifacts: str | Path) -> PerceiveInputs:
    """The perceive stage's inputs. For CLIPSeg this checks the weights folder (and the ONNX export for
    engine=onnx) before any work and fingerprints their content once per plan."""
    if perception.backend != "clipseg":
        return PerceiveInputs(camera, render, perception)
    from singer_core.perception.clipseg import check_weights, folder_digest
    from singer_core.perception.clipseg_onnx import check_onnx, file_digest

    c = perception.clipseg
    digest = folder_digest(check_weights(c.weights))
    onnx_digest = ""
    if c.engine == "onnx":
        onnx = clipseg_onnx_path(perception, artifacts)
        onnx_digest = file_digest(check_onnx(onnx))
        c = dataclasses.replace(c, onnx=str(onnx))
    return PerceiveInputs(camera, render, dataclasses.replace(perception, clipseg=c), digest, onnx_digest)


def _perceive_slice(p: PerceiveInputs) -> dict:
    """Semantic field: camera, render and normaliser. CLIPSeg adds what changes its numbers — the weights'
    and export's content, engine, score, render scale — and leaves out where files live and batch sizes."""
    perception = _drop(p.perception, "rate_hz", "clipseg")
    if p.perception.backend == "clipseg":
        c = p.perception.clipseg
        what = {"engine": c.engine, "score": c.score, "render_scale": c.render_scale, "weights_digest": p.weights_digest}
        if c.engine == "onnx":
            what |= {"onnx_dtype": c.onnx_dtype, "onnx_digest": p.onnx_digest}
        perception["clipseg"] = what
    return {"camera": p.camera, "render": _drop(p.render, "max_batch"), "perception": perception}


def perceive_key(scene: str, centroid: str, rollouts: str, p: PerceiveInputs) -> str:
    return stage_key("perceive", VERSIONS["perceive"], _perceive_slice(p),
                     {"scene": scene, "centroid": centroid, "rollouts": rollouts})


def run_perceive(store: StageStore, scene: str, centroid: str, rollouts: str, p: PerceiveInputs,
                 device: str = "cpu", threads: int | None = None, clipseg=None) -> dict:
    """threads: torch CPU threads while rendering (runner.threads_per_worker): more threads than free
    cores makes CPU splatting 10-50x slower, so workers pin it. clipseg: a loaded `CLIPSeg` checkpoint to
    reuse across batches (perception=clipseg); otherwise it is loaded here. CLIPSeg frames are RGB renders
    at `render_camera`'s resolution; the semantic field renders the query's similarity channel."""
    up = {"scene": scene, "centroid": centroid, "rollouts": rollouts}
    key = perceive_key(scene, centroid, rollouts, p)
    if store.done("perceive", key):
        return store.record("perceive", key)

    def write(tmp: Path) -> dict:
        sc = load_scene(store, scene)
        _, scores = load_centroid(store, centroid)
        with np.load(store.path("rollouts", rollouts) / "rollouts.npz") as z:
            states = z["states"].astype(np.float64)
        renderer = make_renderer(sc, render_camera(p.perception, p.camera), p.render, device)
        query = json.loads((store.path("centroid", centroid) / "centroid.json").read_text())["query"]
        backend = make_backend(p.perception, query, (p.camera.height, p.camera.width), device, clipseg=clipseg,
                               weights_digest=p.weights_digest)
        sim = torch.as_tensor(scores, dtype=torch.float32, device=renderer_device(renderer, device))
        if len(states):
            with torch_threads(threads):
                images, semantic = perceive_sequences(backend, renderer, p.camera, states, sim)
        else:
            images = np.zeros((0, 0, 3, p.camera.height, p.camera.width), np.uint8)
            semantic = np.zeros((0, 0, p.camera.height, p.camera.width), np.float32)
        np.savez(tmp / "obs.npz", image=images, semantic=semantic.astype(np.float16))
        return {"frames": int(images.shape[0] * images.shape[1] if images.ndim == 5 else 0)}

    return store.publish("perceive", key, write, _perceive_slice(p), up)


def renderer_device(renderer, device: str) -> str:
    return str(getattr(renderer, "device", device))


# --- shard (per batch) and dataset ----------------------------------------------------------------
def shard_key(rollouts: str, perceive: str, dataset: DatasetParams, ids: dict) -> str:
    return stage_key("shard", VERSIONS["shard"], {"dataset": dataset, "ids": ids},
                     {"rollouts": rollouts, "perceive": perceive})


def run_shard(store: StageStore, rollouts: str, perceive: str, dataset: DatasetParams, ids: dict,
              action_low: list[float], action_high: list[float]) -> dict:
    """ids: {"scene": name, "query": text}; ids in the arrays are stable hashes of those names."""
    up = {"rollouts": rollouts, "perceive": perceive}
    key = shard_key(rollouts, perceive, dataset, ids)
    if store.done("shard", key):
        return store.record("shard", key)

    def write(tmp: Path) -> dict:
        with np.load(store.path("rollouts", rollouts) / "rollouts.npz") as z:
            ro = {k: z[k] for k in z.files}
        with np.load(store.path("perceive", perceive) / "obs.npz") as z:
            obs = {k: z[k] for k in z.files}
        r, t = ro["states"].shape[:2]
        if r == 0:
            return {"samples": 0}
        sid, qid = stable_id("scene", ids["scene"]), stable_id("query", ids["query"])
        rep = lambda a: np.repeat(np.asarray(a, np.int32), t)  # noqa: E731 - per-rollout id -> per-sample
        batch = {
            "image": obs["image"].reshape(r * t, *obs["image"].shape[2:]),
            "semantic": obs["semantic"].reshape(r * t, *obs["semantic"].shape[2:]),
            "state": ro["states"].reshape(r * t, -1),
            "action": ro["actions"].reshape(r * t, -1),
            "theta": np.repeat(ro["theta"], t, axis=0),
            "t": np.tile(ro["t"], r),
            "scene_id": np.full(r * t, sid, np.int32),
            "query_id": np.full(r * t, qid, np.int32),
            "tree_id": np.full(r * t, stable_id("tree", ids["scene"], ids["query"]), np.int32),
            "branch_id": rep(ro["branch_ids"]),
            "rollout_id": rep(ro["rollout_ids"]),
        }
        ShardWriter(tmp / "staging", dataset, action_low, action_high).write(
            0, batch, scenes={sid: ids["scene"]}, queries={qid: ids["query"]})
        return {"samples": r * t, "windows": r}

    return store.publish("shard", key, write, {"dataset": dataset, "ids": ids}, up)


def dataset_key(shards: list[str], dataset: DatasetParams) -> str:
    return stage_key("dataset", VERSIONS["dataset"], {"dataset": dataset}, {f"shard{i:05d}": k for i, k in enumerate(shards)})


def run_dataset(store: StageStore, shards: list[str], dataset: DatasetParams, config: dict | None = None) -> dict:
    """Assemble the shards (in the given, deterministic order) into one Zarr v3 group."""
    up = {f"shard{i:05d}": k for i, k in enumerate(shards)}
    key = dataset_key(shards, dataset)
    if store.done("dataset", key):
        return store.record("dataset", key)

    def write(tmp: Path) -> dict:
        staging = tmp / "staging"
        staging.mkdir()
        n, used = 0, []
        for k in shards:
            part = store.path("shard", k) / "staging" / "part-000000"
            if part.is_dir():
                (staging / f"part-{n:06d}").symlink_to(part.resolve(), target_is_directory=True)
                n += 1
                used.append(k)
        if n == 0:
            raise SingerError("no expert rollout survived (all were discarded); see the rollout stats in `singer status`")
        out = finalize_dataset(staging, tmp / "dataset.zarr", dataset, config=config or {}, expected_parts=n)
        for link in staging.iterdir():
            link.unlink()
        staging.rmdir()
        from singer_core.data import SingerDataset

        ds = SingerDataset.open(out)
        return {"samples": ds.num_samples, "windows": ds.num_windows, "shards": n, "part_shards": used}

    return store.publish("dataset", key, write, {"dataset": dataset}, up)
