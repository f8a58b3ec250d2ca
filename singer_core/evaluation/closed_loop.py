"""Closed-loop evaluation: controllers fly randomised trials towards a language query, in lockstep.

A trial starts hovering at a free viewpoint ``start_distance`` metres from the query object's nearest
Gaussian (`find_viewpoint` with the object's points, at the centroid's height clamped to ``altitude`` as
the planner does, plus jitter), its heading turned by up to ``yaw_jitter_deg`` while the object stays in view, with θ = (mass,
k_th) randomised as in training. At the on-board perception rate (``perception.rate_hz``, 12 Hz: the
control steps where an update is due) the simulator renders the batch and the perception backend turns
the similarity channel into the turbo heatmap (normalised against the highest score seen so far in the
flight); in between, the controllers get ``semantic=None`` and keep the latest frame. Every control step
(20 Hz) the controller gets only what the drone measures on board (`OBS_KEYS`: no x/y position). A
*privileged* controller (an attribute ``privileged = True``: the expert, a state-input policy) is reset
with the task (``reset(batch, task)``) and also gets `PRIVILEGED_KEYS`: the true state, θ, the
centroid and which flights are still running; one that also sets ``perceives = False`` is flown without
rendering (semantic None, black images) except for the trials kept for the video. Policy and baseline
see exactly what they saw before. A trial ends at a collision, leaving the bounds, the timeout, or after
hovering near-still for ``still_time_s``. Every controller flies the same starts and θ (paired comparison).

Outcomes partition the trials, in priority order (`OUTCOMES`):
    collision    collided with a solid Gaussian or left the navigable bounds
    goal         came within sim.goal_radius (2 m) of the centroid at some point
    not_in_view  the centroid is outside the image at the end
    within_1m    stopped short of the goal region by less than sim.near_radius (1 m)
    beyond_1m    stopped short of the goal region by more than that
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch
from scipy.spatial import cKDTree

from singer_core.dynamics import DroneParams
from singer_core.errors import ConfigError, SingerError
from singer_core.evaluation.params import EvalParams, EvalSplit, EvalTarget  # noqa: F401 - their old home, still imported
from singer_core.geometry import quat_from_euler, yaw_of
from singer_core.perception.clock import advance, perception_due
from singer_core.perception.factory import make_backend, render_camera
from singer_core.perception.params import PerceptionParams
from singer_core.render import RenderOutput, make_renderer
from singer_core.render.base import Renderer
from singer_core.render.camera import CameraParams
from singer_core.render.params import RenderParams
from singer_core.scene.gaussian_scene import GaussianScene
from singer_core.sim import SimParams, Simulator, find_viewpoint, without_object
from singer_core.sim.rollouts import RandomizationParams

OBS_KEYS = ("t", "altitude", "velocity", "quat", "semantic", "image")
PRIVILEGED_KEYS = ("state", "theta", "target", "active")
OUTCOMES = ("goal", "within_1m", "beyond_1m", "not_in_view", "collision")
SUCCESS_OUTCOMES = ("goal", "within_1m", "beyond_1m")
FAILURE_OUTCOMES = ("collision", "not_in_view")


class EvaluationError(SingerError):
    """The evaluation cannot run as asked (empty split, bad controller output, mismatched sizes)."""


class Controller(Protocol):
    """What the evaluation flies: explicit per-flight state in, (state, command) out.

    obs: dict with exactly OBS_KEYS — t [B] s, altitude [B] m above the floor (-z), velocity [B, 3]
    world m/s, quat [B, 4] xyzw, semantic [B, H, W] raw query score (None between perception updates),
    image [B, 3, H, W] uint8 turbo (the latest).
    u: [B, 4] [normalised thrust, body rates rad/s].
    """

    def reset(self, batch: int) -> Any: ...

    def act(self, state: Any, obs: Mapping[str, np.ndarray]) -> tuple[Any, np.ndarray]: ...


class PrivilegedController(Protocol):
    """A controller that knows what the drone cannot measure (the evaluation's `expert` rung).

    reset gets the task being flown (its scene, query and centroid); obs has OBS_KEYS plus
    PRIVILEGED_KEYS — state [B, 10] true [p, v, q] world, theta [B, 2] true (mass kg, k_th N), target
    [B, 3] the located centroid, active [B] bool the flights still running (the others' commands are
    ignored). perceives: False skips rendering for it (nothing in obs["semantic"] / obs["image"]).
    """

    privileged: bool
    perceives: bool

    def reset(self, batch: int, task: EvalTask) -> Any: ...

    def act(self, state: Any, obs: Mapping[str, np.ndarray]) -> tuple[Any, np.ndarray]: ...


def is_privileged(controller: Any) -> bool:
    """Whether the evaluation hands `controller` the privileged observations (PrivilegedController)."""
    return bool(getattr(controller, "privileged", False))


class PolicyController:
    """Adapter: singer_core.policy.PolicyRuntime (reset / step) behind the Controller protocol."""

    def __init__(self, runtime: Any) -> None:
        self.runtime = runtime

    def reset(self, batch: int) -> Any:
        return self.runtime.reset(batch)

    def act(self, state: Any, obs: Mapping[str, np.ndarray]) -> tuple[Any, np.ndarray]:
        cfg = self.runtime.cfg
        sem = obs["semantic"]
        if sem is not None and tuple(sem.shape[1:]) != (cfg.image_height, cfg.image_width):
            raise EvaluationError(
                f"the policy sees {cfg.image_width}x{cfg.image_height} images but the evaluation camera renders "
                f"{sem.shape[2]}x{sem.shape[1]}; set camera.width/height to the policy's image size"
            )
        onboard = np.concatenate([obs["altitude"][:, None], obs["velocity"], obs["quat"]], axis=1)
        return self.runtime.step(state, onboard.astype(np.float32), sem, obs["t"])


# --- parameters ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FlightSetup:
    """Everything fixed across targets: the airframe, camera, renderer, simulator and perception
    parameters, the θ randomisation of training, and the torch device for rendering."""

    drone: DroneParams
    camera: CameraParams
    render: RenderParams
    sim: SimParams
    perception: PerceptionParams
    randomization: RandomizationParams
    device: str = "cpu"


@dataclass
class EvalTask:
    """One (scene, query) ready to fly: target [3] world m (the located centroid) and similarity [N]
    per-Gaussian score splatted as the semantic channel (semantics.query_scores); points [K, 3] the located
    object's own Gaussians (Localisation.points), so starts see it as an object, or None (they aim at the centroid)."""

    scene: GaussianScene
    query: str
    target: np.ndarray
    similarity: np.ndarray
    points: np.ndarray | None = None


def prepare_task(scene: GaussianScene, query: str, encoder: Any, semantics: Any) -> EvalTask:
    """Locate ``query`` in ``scene`` and compute its per-Gaussian score, as data generation does."""
    from singer_core.semantics import label_embeddings, locate, query_scores
    from singer_core.semantics.field import query_embedding

    emb = label_embeddings(scene, encoder)
    loc = locate(scene, query, encoder, semantics, label_emb=emb)
    scores = query_scores(scene, emb, query_embedding(encoder, query, semantics), semantics, label=loc.label)
    return EvalTask(scene, query, loc.centroid, scores, loc.points)


# --- results ------------------------------------------------------------------------------------------
@dataclass
class TrialResult:
    """One flight. positions: [T+1, 3] world m (start included); distance: [T+1] m to the centroid;
    video_rgb / video_heatmap: [T, H, W, 3] uint8 when kept for the MP4, else None. Stopping (issue 14 §3):
    time_in_goal s spent within sim.goal_radius (control steps there x dt), final_speed m/s at the end,
    ended_in_goal whether the flight ended inside the goal region (a crash there stays a collision).
    states: [T+1, 10] the true [p, v, q] at every control step (what DAgger relabels)."""

    controller: str
    split: str
    scene: str
    query: str
    trial: int
    outcome: str
    end_reason: str
    reached_goal: bool
    sub_metre: bool
    stopped_short: bool
    collision: bool
    out_of_bounds: bool
    not_in_view: bool
    time_to_goal: float | None
    final_distance: float
    min_distance: float
    duration: float
    theta: list[float]
    target: np.ndarray
    positions: np.ndarray
    distance: np.ndarray
    video_rgb: np.ndarray | None = None
    video_heatmap: np.ndarray | None = None
    time_in_goal: float = 0.0
    final_speed: float = 0.0
    ended_in_goal: bool = False
    states: np.ndarray | None = None

    def to_json(self) -> dict:
        """Summary without the arrays (the trajectory goes to plots, the frames to the MP4)."""
        keys = ("controller", "split", "scene", "query", "trial", "outcome", "end_reason", "reached_goal",
                "sub_metre", "stopped_short", "collision", "out_of_bounds", "not_in_view", "time_to_goal",
                "final_distance", "min_distance", "duration", "theta", "time_in_goal", "final_speed", "ended_in_goal")
        out = {k: getattr(self, k) for k in keys}
        out["start"] = [float(v) for v in self.positions[0]]
        out["end"] = [float(v) for v in self.positions[-1]]
        out["target"] = [float(v) for v in self.target]
        return out


def classify(collided: bool, out_of_bounds: bool, reached: bool, in_view_end: bool, final_distance: float,
             sim: SimParams) -> str:
    """The outcome category of one trial (priority order in the module docstring)."""
    if collided or out_of_bounds:
        return "collision"
    if reached:
        return "goal"
    if not in_view_end:
        return "not_in_view"
    return "within_1m" if final_distance - sim.goal_radius <= sim.near_radius else "beyond_1m"


# --- starts -------------------------------------------------------------------------------------------
def sample_starts(task: EvalTask, setup: FlightSetup, params: EvalParams, rng: np.random.Generator,
                  n: int) -> tuple[np.ndarray, np.ndarray]:
    """n hovering start states x0 [n, 10] with the object in view (the centroid when task.points is None), and
    θ [n, 2] randomised like training."""
    if params.start_distance[0] <= setup.sim.goal_radius:
        raise ConfigError(f"eval.start_distance[0]={params.start_distance[0]} must exceed sim.goal_radius="
                          f"{setup.sim.goal_radius}, or trials would start inside the goal region")
    scene, target = task.scene, np.asarray(task.target, dtype=np.float64)
    solid = scene.opaque_points(setup.sim.collision_min_opacity)
    obj = task.points
    tree = cKDTree(solid if obj is None else without_object(solid, obj))
    seen = target[None] if obj is None else obj[np.linspace(0, len(obj) - 1, min(len(obj), 256)).astype(int)]
    lo_h, hi_h = params.altitude
    x0 = np.empty((n, 10))
    for i in range(n):
        for _ in range(50):
            h = float(np.clip(-target[2], lo_h, hi_h)) + rng.uniform(-params.altitude_jitter, params.altitude_jitter)
            z = float(np.clip(-h, scene.bounds_min[2], scene.bounds_max[2]))
            x = find_viewpoint(solid, scene.bounds_min, scene.bounds_max, target, params.start_clearance,
                               tuple(params.start_distance), rng, altitude=z, tree=tree, object_points=obj)
            base_yaw = float(yaw_of(x[6:10]))
            for jitter in [*rng.uniform(-1, 1, 8) * math.radians(params.yaw_jitter_deg), 0.0]:
                q = quat_from_euler(0.0, 0.0, base_yaw + jitter)
                if setup.camera.in_view(np.repeat(x[None, :3], len(seen), 0), np.repeat(q[None], len(seen), 0),
                                        seen).any():
                    x[6:10] = q
                    break
            else:
                continue  # even facing the centroid it is outside the image (too steep): new viewpoint
            x0[i] = x
            break
        else:
            raise EvaluationError(f"no start {params.start_distance} m from '{task.query}' in scene '{scene.name}' "
                                  f"keeps the query in view; widen eval.start_distance or eval.altitude")
    lo_m, hi_m = setup.randomization.mass_scale
    lo_k, hi_k = setup.randomization.k_th_scale
    theta = setup.drone.theta * np.stack([rng.uniform(lo_m, hi_m, n), rng.uniform(lo_k, hi_k, n)], axis=1)
    return x0, theta


def observation(x: np.ndarray, t: float, semantic: np.ndarray | None, image: np.ndarray) -> dict[str, np.ndarray]:
    """What the drone measures on board (OBS_KEYS) from full states x [B, 10]; x/y never leave here.
    semantic: the new raw frame [B, H, W], or None when no perception update is due this step."""
    b = x.shape[0]
    return {"t": np.full(b, float(t)), "altitude": -x[:, 2].copy(), "velocity": x[:, 3:6].copy(),
            "quat": x[:, 6:10].copy(), "semantic": semantic, "image": image}


# --- the loop -----------------------------------------------------------------------------------------
def _render_active(sim: Simulator, x: np.ndarray, channels: torch.Tensor | None, active: np.ndarray,
                   renderer: Renderer | None = None) -> RenderOutput:
    """Render only the flights still running; finished ones get black frames (same batch layout).
    renderer: another view of the same camera mount (CLIPSeg's RGB at its render scale); default the simulator's."""
    idx = np.flatnonzero(active)
    poses = torch.as_tensor(sim.camera.world_from_camera(x[idx, :3], x[idx, 6:10]), dtype=torch.float32)
    sub = (renderer or sim.renderer).render(poses, channels)
    if len(idx) == len(x):
        return sub
    b = len(x)

    def full(a: torch.Tensor) -> torch.Tensor:
        out = a.new_zeros((b, *a.shape[1:]))
        out[torch.as_tensor(idx, device=a.device)] = a
        return out

    return RenderOutput(rgb=full(sub.rgb), depth=full(sub.depth), alpha=full(sub.alpha),
                        channels=None if sub.channels is None else full(sub.channels))


def fly_trials(controller: Controller, task: EvalTask, setup: FlightSetup, params: EvalParams, x0: np.ndarray,
               theta: np.ndarray, *, name: str = "controller", split: str = "", first_trial: int = 0,
               record_video: int = 0, renderer: Renderer | None = None, backend: Any = None,
               rgb_renderer: Renderer | None = None) -> list[TrialResult]:
    """Fly B trials in lockstep from x0 [B, 10] with θ [B, 2]; keep frames of the first record_video.

    backend: the perception backend for task.query (default: `make_backend(setup.perception, ...)`);
    rgb_renderer: for a backend that reads RGB (CLIPSeg), the scene at `render_camera`'s resolution.
    """
    x0 = np.atleast_2d(np.asarray(x0, dtype=np.float64))
    b, drone = x0.shape[0], setup.drone
    renderer = renderer or make_renderer(task.scene, setup.camera, setup.render, setup.device)
    sim = Simulator(task.scene, drone, setup.camera, setup.sim, renderer=renderer, target=task.target)
    backend = backend or make_backend(setup.perception, task.query, (setup.camera.height, setup.camera.width), setup.device)
    if backend.inputs == "rgb" and rgb_renderer is None:
        rgb_renderer = make_renderer(task.scene, render_camera(setup.perception, setup.camera), setup.render, setup.device)
    channels = torch.as_tensor(np.asarray(task.similarity, np.float32)[:, None], device=setup.device)
    steps = max(1, int(round(params.duration_s * drone.control_hz)))
    still_steps = max(1, int(round(params.still_time_s * drone.control_hz)))

    privileged = is_privileged(controller)
    perceives = not privileged or bool(getattr(controller, "perceives", True)) or record_video > 0
    state = sim.reset(x0, theta)
    info = sim.info(state)
    cstate, pstate = (controller.reset(b, task) if privileged else controller.reset(b)), backend.reset(b)
    states = np.full((b, steps + 1, 10), np.nan)
    states[:, 0] = x0
    dist = np.full((b, steps + 1), np.nan)
    in_view = np.zeros((b, steps + 1), bool)
    dist[:, 0], in_view[:, 0] = info.distance, info.in_view
    end = np.full(b, steps)
    reason = np.array(["timeout"] * b, dtype=object)
    active = ~(state.collided | state.out_of_bounds)
    reason[~active] = np.where(state.collided[~active], "collision", "out_of_bounds")
    end[~active] = 0
    still = np.zeros(b, int)
    rec = min(record_video, b)
    video_rgb = np.zeros((rec, steps, setup.camera.height, setup.camera.width, 3), np.uint8)
    video_heat = np.zeros_like(video_rgb)
    # Perception runs on its own clock (perception.rate_hz, as on board): only the control steps where an
    # update is due are rendered; in between the controllers get semantic=None and keep the latest frame.
    # Every flight of the batch starts at t = 0, so one clock serves all of them.
    period = 1.0 / setup.perception.rate_hz
    next_frame = np.full(1, -np.inf)
    images = np.zeros((b, 3, setup.camera.height, setup.camera.width), np.uint8)
    rgb = np.zeros((b, setup.camera.height, setup.camera.width, 3), np.uint8)

    for k in range(steps):
        if not active.any():
            break
        t = k * drone.dt
        raw = None
        if perceives and perception_due(t, next_frame)[0]:
            frames = _render_active(sim, state.x, channels, active)
            seen = frames if backend.inputs == "channels" else _render_active(sim, state.x, None, active, rgb_renderer)
            pstate, images, raw = backend.perceive(pstate, seen)
            next_frame = advance(t, next_frame, np.ones(1, bool), period)
            if rec:
                rgb = (frames.rgb[:rec].clamp(0, 1).cpu().numpy() * 255).round().astype(np.uint8)
        obs = observation(state.x, t, raw, images)
        if privileged:
            obs |= {"state": state.x.copy(), "theta": np.array(theta, dtype=np.float64),
                    "target": np.tile(np.asarray(task.target, np.float64), (b, 1)), "active": active.copy()}
        cstate, u = controller.act(cstate, obs)
        u = np.asarray(u, dtype=np.float64)
        if u.shape != (b, 4) or not np.isfinite(u[active]).all():
            raise EvaluationError(f"controller '{name}' returned commands of shape {u.shape} (need [{b}, 4], finite) "
                                  f"at t={k * drone.dt:.2f} s in '{task.query}'")
        if rec:  # what the drone saw at this step: the latest frame
            video_rgb[:, k] = rgb[:rec]
            video_heat[:, k] = images[:rec].transpose(0, 2, 3, 1)
        prev = state
        state, _ = sim.step(state, np.where(active[:, None], u, 0.0))
        for arr_new, arr_old in ((state.x, prev.x), (state.t, prev.t), (state.collided, prev.collided),
                                 (state.out_of_bounds, prev.out_of_bounds)):
            arr_new[~active] = arr_old[~active]  # finished flights stay frozen
        info = sim.info(state)
        states[active, k + 1] = state.x[active]
        dist[active, k + 1], in_view[active, k + 1] = info.distance[active], info.in_view[active]

        rot = 2.0 * np.arccos(np.clip(np.abs(np.sum(state.x[:, 6:10] * prev.x[:, 6:10], axis=1)), 0.0, 1.0))
        calm = (np.linalg.norm(state.x[:, 3:6], axis=1) < params.still_speed) & (rot / drone.dt < params.still_rate)
        still = np.where(calm, still + 1, 0)
        crashed = active & (state.collided | state.out_of_bounds)
        stopped = active & ~crashed & (still >= still_steps)
        reason[crashed] = np.where(state.collided[crashed], "collision", "out_of_bounds")
        reason[stopped] = "still"
        end[crashed | stopped] = k + 1
        active &= ~(crashed | stopped)

    results = []
    for i in range(b):
        e = int(end[i])
        d_i = dist[i, : e + 1]
        hit = np.flatnonzero(d_i <= setup.sim.goal_radius)
        reached = bool(len(hit))
        outcome = classify(bool(state.collided[i]), bool(state.out_of_bounds[i]), reached, bool(in_view[i, e]),
                           float(d_i[-1]), setup.sim)
        results.append(TrialResult(
            controller=name, split=split, scene=task.scene.name, query=task.query, trial=first_trial + i,
            outcome=outcome, end_reason=str(reason[i]), reached_goal=reached,
            sub_metre=bool(np.nanmin(d_i) < setup.sim.near_radius), stopped_short=outcome == "beyond_1m",
            collision=bool(state.collided[i]), out_of_bounds=bool(state.out_of_bounds[i]),
            not_in_view=not bool(in_view[i, e]), time_to_goal=float(hit[0] * drone.dt) if reached else None,
            final_distance=float(d_i[-1]), min_distance=float(np.nanmin(d_i)), duration=float(e * drone.dt),
            theta=[float(v) for v in theta[i]], target=np.asarray(task.target, np.float64).copy(),
            positions=states[i, : e + 1, :3].copy(), distance=d_i.copy(),
            video_rgb=video_rgb[i, :e].copy() if i < rec else None,
            video_heatmap=video_heat[i, :e].copy() if i < rec else None,
            time_in_goal=float(np.count_nonzero(d_i[1:] <= setup.sim.goal_radius) * drone.dt),
            final_speed=float(np.linalg.norm(state.x[i, 3:6])), ended_in_goal=bool(d_i[-1] <= setup.sim.goal_radius),
            states=states[i, : e + 1].copy(),
        ))
    return results


def split_seed(name: str) -> int:
    """A split's own seed stream, from its name: evaluating a split alone or with others gives the same starts."""
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:4], "little")


def evaluate(controllers: Mapping[str, Controller], splits: Mapping[str, Sequence[EvalTask]], setup: FlightSetup,
             params: EvalParams, progress: Callable[[str], None] | None = None) -> list[TrialResult]:
    """Fly params.trials_per_split trials per split and controller; the same starts and θ for every controller.

    splits: split name -> the tasks of its targets (built scenes, located queries), in target order.
    """
    if not controllers:
        raise EvaluationError("evaluate got no controllers; pass e.g. {'policy': ..., 'baseline': ...}")
    if not splits:
        raise EvaluationError("evaluate got no splits; pass {split name: [EvalTask, ...]}")
    results: list[TrialResult] = []
    renderers: dict[int, Renderer] = {}
    rgb_renderers: dict[int, Renderer] = {}
    clipseg = None
    if setup.perception.backend == "clipseg":  # load the checkpoint once for every target and controller
        from singer_core.perception.clipseg import load_clipseg

        c = setup.perception.clipseg
        clipseg = load_clipseg(c.weights, "cpu" if c.engine == "onnx" else setup.device)
    for split, tasks in splits.items():
        if not tasks:
            raise EvaluationError(f"split '{split}' has no targets; list at least one {{scene, query}} in eval.splits")
        per_task = [params.trials_per_split // len(tasks) + (j < params.trials_per_split % len(tasks))
                    for j in range(len(tasks))]
        trial0 = 0
        for t_idx, (task, n) in enumerate(zip(tasks, per_task)):
            if n == 0:
                continue
            rng = np.random.default_rng(np.random.SeedSequence(params.seed, spawn_key=(split_seed(split), t_idx)))
            x0, theta = sample_starts(task, setup, params, rng, n)
            if id(task.scene) not in renderers:  # one renderer per scene, shared by its targets
                renderers[id(task.scene)] = make_renderer(task.scene, setup.camera, setup.render, setup.device)
            renderer = renderers[id(task.scene)]
            backend = make_backend(setup.perception, task.query, (setup.camera.height, setup.camera.width), setup.device,
                                   clipseg=clipseg)
            if backend.inputs == "rgb" and id(task.scene) not in rgb_renderers:
                rgb_renderers[id(task.scene)] = make_renderer(task.scene, render_camera(setup.perception, setup.camera),
                                                              setup.render, setup.device)
            for name, ctrl in controllers.items():
                for a in range(0, n, params.batch_size):
                    c = slice(a, min(n, a + params.batch_size))
                    video = max(0, min(params.video_trials - (trial0 + a), c.stop - c.start))
                    if progress:
                        progress(f"{split}: {name} on '{task.query}' ({task.scene.name}) trials {trial0 + a}-"
                                 f"{trial0 + c.stop - 1}")
                    results += fly_trials(ctrl, task, setup, params, x0[c], theta[c], name=name, split=split,
                                          first_trial=trial0 + a, record_video=video, renderer=renderer, backend=backend,
                                          rgb_renderer=rgb_renderers.get(id(task.scene)))
            trial0 += n
    return results
