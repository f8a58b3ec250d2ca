"""The simulator loop: batched dynamics, rendering at the control rate, collisions and metrics.

State is explicit (`SimState`), passed in and returned, so a caller can branch, batch or replay
rollouts; the `Simulator` holds only what is fixed for a scene (the KD-tree, the renderer).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch
from scipy.spatial import cKDTree

from singer_core.dynamics import DroneParams, clip_input, rk4_step
from singer_core.errors import SingerError
from singer_core.render.base import Renderer, RenderOutput
from singer_core.render.camera import CameraParams
from singer_core.scene.gaussian_scene import GaussianScene
from singer_core.sim.params import SimParams


@dataclass
class SimState:
    """x: [B, 10] drone states; theta: [B, 2] (mass, k_th) per drone; t: [B] seconds;
    collided / out_of_bounds: [B] bool, sticky once set."""

    x: np.ndarray
    theta: np.ndarray
    t: np.ndarray
    collided: np.ndarray
    out_of_bounds: np.ndarray


@dataclass
class StepInfo:
    """Per-drone metrics after a step. distance: [B] metres to the target centroid (NaN without a
    target); in_view: [B] whether the centroid projects into the image; clearance: [B] metres from
    the drone centre to the nearest solid Gaussian."""

    distance: np.ndarray
    in_view: np.ndarray
    clearance: np.ndarray
    collided: np.ndarray
    out_of_bounds: np.ndarray


class Simulator:
    """Steps a batch of drones through one GaussianScene."""

    def __init__(
        self,
        scene: GaussianScene,
        drone: DroneParams,
        camera: CameraParams,
        params: SimParams,
        renderer: Renderer | None = None,
        target: np.ndarray | None = None,
    ) -> None:
        self.scene, self.drone, self.camera, self.params = scene, drone, camera, params
        self.renderer = renderer
        self.target = None if target is None else np.asarray(target, dtype=np.float64).reshape(3)
        solid = scene.opaque_points(params.collision_min_opacity)
        if len(solid) == 0:
            raise SingerError(f"scene '{scene.name}' has no Gaussian with opacity >= sim.collision_min_opacity")
        self._tree = cKDTree(solid)

    def reset(self, x0: np.ndarray, theta: np.ndarray | None = None) -> SimState:
        """x0: [B, 10]; theta: [B, 2] or None for the nominal airframe."""
        x0 = np.atleast_2d(np.asarray(x0, dtype=np.float64)).copy()
        b = x0.shape[0]
        th = np.broadcast_to(self.drone.theta if theta is None else theta, (b, 2)).astype(np.float64).copy()
        state = SimState(x0, th, np.zeros(b), np.zeros(b, bool), np.zeros(b, bool))
        self._flag(state)
        return state

    def clearance(self, positions: np.ndarray) -> np.ndarray:
        """[B, 3] -> [B] distance to the nearest solid Gaussian mean."""
        d, _ = self._tree.query(np.atleast_2d(positions))
        return d

    def _flag(self, state: SimState) -> np.ndarray:
        p = state.x[:, :3]
        clear = self.clearance(p)
        state.collided |= clear < self.drone.radius
        lo, hi = self.scene.bounds_min, self.scene.bounds_max
        state.out_of_bounds |= np.any((p < lo) | (p > hi), axis=1)
        return clear

    def step(self, state: SimState, u: np.ndarray) -> tuple[SimState, StepInfo]:
        """Advance every drone by one control period under zero-order-held inputs u: [B, 4]."""
        u = clip_input(np.atleast_2d(u), self.drone)
        x = rk4_step(state.x, u, state.theta, self.drone.dt, self.drone.substeps, self.drone.gravity)
        new = replace(state, x=x, t=state.t + self.drone.dt, collided=state.collided.copy(),
                      out_of_bounds=state.out_of_bounds.copy())
        clear = self._flag(new)
        return new, self.info(new, clear)

    def info(self, state: SimState, clearance: np.ndarray | None = None) -> StepInfo:
        p, q = state.x[:, :3], state.x[:, 6:10]
        if self.target is None:
            dist = np.full(len(p), np.nan)
            in_view = np.zeros(len(p), bool)
        else:
            dist = np.linalg.norm(p - self.target, axis=1)
            in_view = self.camera.in_view(p, q, np.broadcast_to(self.target, p.shape))
        clear = self.clearance(p) if clearance is None else clearance
        return StepInfo(dist, in_view, clear, state.collided.copy(), state.out_of_bounds.copy())

    def render(self, state: SimState, channels: torch.Tensor | None = None) -> RenderOutput:
        """Render what each drone's camera sees. channels: [N, C] per-Gaussian values or None."""
        if self.renderer is None:
            raise SingerError("this Simulator was built without a renderer; pass renderer=make_renderer(...)")
        poses = self.camera.world_from_camera(state.x[:, :3], state.x[:, 6:10])
        return self.renderer.render(torch.as_tensor(poses, dtype=torch.float32), channels)
