"""Choosing camera poses that look at a target from free space (for `singer render` and
evaluation starts with the query in view)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from singer_core.errors import SingerError
from singer_core.geometry import quat_from_euler


def look_at_pose(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Drone state x [10] at ``position`` (hovering, level) whose heading points at ``target``."""
    position = np.asarray(position, dtype=np.float64)
    d = np.asarray(target, dtype=np.float64) - position
    yaw = float(np.arctan2(d[1], d[0]))
    x = np.zeros(10)
    x[:3] = position
    x[6:10] = quat_from_euler(0.0, 0.0, yaw)
    return x


def without_object(points: np.ndarray, object_points: np.ndarray) -> np.ndarray:
    """``points`` [M, 3] less those that are the object's own Gaussians (means equal to one of
    ``object_points`` [K, 3]): the obstacles a sight line to that object must avoid."""
    if len(points) == 0 or len(object_points) == 0:
        return np.asarray(points)
    own = cKDTree(np.asarray(object_points, dtype=np.float64)).query(points, distance_upper_bound=1e-6)[0] < 1e-6
    return np.asarray(points)[~own]


def _sight_clear(tree: cKDTree, p: np.ndarray, end: np.ndarray, clearance: float, r: float) -> bool:
    """Whether the segment p -> end stays 0.5 * clearance from ``tree``'s points, except its last metre
    (r: the segment's length in metres, as its caller measures it)."""
    seg = np.linspace(0.0, max(0.0, 1.0 - 1.0 / max(r, 1e-6)), 24)[:, None]
    return bool(np.all(tree.query(p + seg * (end - p))[0] >= 0.5 * clearance))


def find_viewpoint(
    points: np.ndarray,
    bounds_min: np.ndarray,
    bounds_max: np.ndarray,
    target: np.ndarray,
    clearance: float,
    distance: tuple[float, float],
    rng: np.random.Generator,
    altitude: float | None = None,
    tries: int = 2000,
    tree: cKDTree | None = None,
    object_points: np.ndarray | None = None,
) -> np.ndarray:
    """Sample a free position ``distance`` metres from ``target`` with a clear line of sight.

    points: [M, 3] solid Gaussian means; altitude: world z to fly at (default: the target's, clipped
    into bounds). Returns a hovering state x [10] facing the target. Without ``object_points`` the
    line of sight runs to the centroid ``target`` and must stay ``clearance`` metres from every point
    until its last metre. With ``object_points`` [K, 3] (the located object's own Gaussians, e.g.
    ``Localisation.points``) the object is seen as an object, because a large one's centroid lies
    inside it (a fountain) or in the open middle of it (a hedge ring): the position keeps
    ``distance[0]`` (horizontal) from the centroid, as before (evaluation's goal region is around
    it), and ``clearance`` from the object, but it is at most ``distance[1]`` from the nearest
    Gaussian aimed at, where the sight line ends; the object's own Gaussians are no obstacle to
    that line, and the pose faces that surface point. The surface points
    aimed at are those within 1 m of the flight height when there are any, so a tall object (a
    tree) is seen from flight altitude, not at its centroid's height. ``tree`` is then a cKDTree of
    ``without_object(points, object_points)``.
    """
    target = np.asarray(target, dtype=np.float64)
    z = float(np.clip(target[2] if altitude is None else altitude, bounds_min[2], bounds_max[2]))
    if object_points is not None and len(object_points):
        return _view_object(points, bounds_min, bounds_max, np.asarray(object_points, dtype=np.float64), z,
                            clearance, distance, rng, tries, tree, target)
    tree = tree or cKDTree(points)
    for _ in range(tries):
        r = rng.uniform(*distance)
        a = rng.uniform(0, 2 * np.pi)
        p = np.array([target[0] + r * np.cos(a), target[1] + r * np.sin(a), z])
        if np.any(p < bounds_min) or np.any(p > bounds_max):
            continue
        if tree.query(p)[0] < clearance:
            continue
        if _sight_clear(tree, p, target, clearance, r):
            return look_at_pose(p, target)
    raise _no_viewpoint(distance, target)


def _view_object(points, bounds_min, bounds_max, surface, z, clearance, distance, rng, tries, tree, target):
    """find_viewpoint for an object given by its Gaussians ``surface`` [K, 3] (see there)."""
    tree = tree or cKDTree(without_object(points, surface))
    own = cKDTree(surface)
    band = np.abs(surface[:, 2] - z) <= 1.0
    aims = surface[band] if band.any() else surface
    aim_tree = cKDTree(aims)
    for _ in range(tries):
        s = aims[rng.integers(len(aims))]
        r = rng.uniform(*distance)
        a = rng.uniform(0, 2 * np.pi)
        p = np.array([s[0] + r * np.cos(a), s[1] + r * np.sin(a), z])
        if np.any(p < bounds_min) or np.any(p > bounds_max):
            continue
        if np.linalg.norm((p - target)[:2]) < distance[0]:  # outside the goal region around the centroid
            continue
        if tree.query(p)[0] < clearance or own.query(p)[0] < clearance:
            continue
        end = aims[aim_tree.query(p)[1]]  # the nearest surface point aimed at
        if np.linalg.norm((end - p)[:2]) > distance[1]:
            continue
        if _sight_clear(tree, p, end, clearance, float(np.linalg.norm(end - p))):
            return look_at_pose(p, end)
    raise _no_viewpoint(distance, target)


def _no_viewpoint(distance: tuple[float, float], target: np.ndarray) -> SingerError:
    return SingerError(
        f"no free viewpoint {distance[0]:.1f}-{distance[1]:.1f} m from {np.round(target, 2).tolist()} with a clear "
        f"line of sight; pass view.pose=[x,y,z,yaw_deg] or pick another query"
    )
