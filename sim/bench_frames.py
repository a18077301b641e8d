"""Labelled sensor frames for the perception benchmark: sweeps and stereo captures with a
true planar-surface label per point.

Each frame is one stop-and-look (:func:`sim.scanning.stand_and_scan`) of the robot, and
every point of its lidar and stereo clouds carries the planar face of the world it
actually hit (tread tops, risers, step sides, the landing, the floor, the side wall), or
-1 (no return, a non-planar geom such as a rail or the newel, the robot itself).

How points are labelled:

- Planar faces come from the compiled model: the floor plane, the 6 faces of each box,
  and, for meshes (the step prisms), the mesh triangles grouped by plane (normal and
  offset rounded to ``_PLANE_ROUND`` = 1 mm / 1e-3), each group one face.
- Lidar: ``Sweep.geom_ids`` names the hit geom per beam; the noise-free hit point
  (``ranges_true`` from the true pose) picks the geom's face whose plane is nearest,
  accepted within ``_FACE_TOL`` = 1 cm.
- Stereo: the scan's look-around views merged into one depth image, as the mission sees it
  (:func:`sim.scanning.stand_and_scan`); each point's ray from the reference camera is cast
  against the world and the true hit picks the face the same way (:func:`_stereo_labels`).

Stances: frame 0 is the start pose; frame k >= 1 stands with both feet on tread
``k * treads_per_stance`` (climbed with :func:`sim.climb.climb` on the ground truth),
until the top of the flight; further frames repeat the cycle from a fresh start pose
with the next seed, so every frame has its own sensor noise.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from perception.benchmark import LabelledFrame
from perception.range_image import sweep_line_order
from sim.climb import climb
from sim.controller import WholeBodyController
from sim.scanning import stand_and_scan
from sim.stereo import StereoRig
from sim.world import World

_PLANE_ROUND = 3  # decimals of normal components [-] and offsets [m] (1 mm) per face
_FACE_TOL = 0.01  # largest distance of a true hit from its face's plane [m]


def world_faces(model: mujoco.MjModel, data: mujoco.MjData) -> dict[int, np.ndarray]:
    """Planar faces of the world body's geoms: geom id -> (F, 4) rows ``(n, d)``, n.p = d.

    Uses ``data``'s geom poses (call after ``mj_forward``); non-planar geoms are absent.
    """
    faces: dict[int, np.ndarray] = {}
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != 0:
            continue
        R = data.geom_xmat[g].reshape(3, 3)
        p = data.geom_xpos[g]
        kind = model.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_PLANE:
            n = R[:, 2]
            faces[g] = np.array([[*n, n @ p]])
        elif kind == mujoco.mjtGeom.mjGEOM_BOX:
            rows = []
            for axis in range(3):
                for sign in (1.0, -1.0):
                    n = sign * R[:, axis]
                    rows.append([*n, n @ p + model.geom_size[g][axis]])
            faces[g] = np.array(rows)
        elif kind == mujoco.mjtGeom.mjGEOM_MESH:
            m = model.geom_dataid[g]
            va, vn = model.mesh_vertadr[m], model.mesh_vertnum[m]
            fa, fn = model.mesh_faceadr[m], model.mesh_facenum[m]
            v = model.mesh_vert[va : va + vn] @ R.T + p
            tri = v[model.mesh_face[fa : fa + fn]]
            n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            length = np.linalg.norm(n, axis=1)
            keep = length > 1e-12
            n = n[keep] / length[keep, None]
            d = np.einsum("ij,ij->i", n, tri[keep, 0])
            planes = np.round(np.column_stack([n, d]), _PLANE_ROUND) + 0.0  # -0.0 -> 0.0
            faces[g] = np.unique(planes, axis=0)
    return faces


def label_points(
    points_in_world: np.ndarray, geom_ids: np.ndarray, faces: dict[int, np.ndarray]
) -> np.ndarray:
    """Face label per point: ``1000 * geom + face``, -1 off any planar world face.

    Args:
        points_in_world: True hit points, (N, 3) [m]; NaN rows for no hit.
        geom_ids: Hit geom per point, (N,), -1 for none.
        faces: :func:`world_faces`.
    """
    labels = np.full(len(geom_ids), -1, np.int64)
    for g, planes in faces.items():
        idx = np.flatnonzero(geom_ids == g)
        if len(idx) == 0:
            continue
        pts = points_in_world[idx]
        dist = np.abs(pts @ planes[:, :3].T - planes[:, 3])
        best = np.argmin(np.nan_to_num(dist, nan=np.inf), axis=1)
        ok = dist[np.arange(len(idx)), best] <= _FACE_TOL
        labels[idx[ok]] = 1000 * g + best[ok]
    return labels


def _lidar_labels(sweep, faces) -> np.ndarray:
    """Labels in the row order of ``sweep.to_cloud()`` (lines sorted by reported pitch)."""
    a = sweep.beam_angles
    beams = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)  # lidar x-y plane
    T = sweep.T_world_lidar_true
    r = sweep.ranges_true
    pts = np.einsum("lij,bj->lbi", T[:, :3, :3], beams) * r[..., None] + T[:, None, :3, 3]
    labels = label_points(pts.reshape(-1, 3), sweep.geom_ids.ravel(), faces)
    order = sweep_line_order(sweep.T_world_lidar)
    cols = np.argsort(a, kind="stable")
    return labels.reshape(r.shape)[order][:, cols].ravel()


def _stereo_labels(model: mujoco.MjModel, data: mujoco.MjData, cloud, faces) -> np.ndarray:
    """Labels of a (merged) stereo depth image's pixels, row-major, by ray casting.

    Each valid point's ray from the reference camera (``cloud.T_world_camera``; the merged
    image of :func:`perception.depth_filter.merge_views` is a pinhole image of that camera)
    is cast against all geoms (a hit on the robot's own body gives -1); the noise-free hit
    picks the face (:func:`label_points`), whatever the point's own range error, as a
    per-pixel ground truth does. On a single view this is the pixel's true surface (99.98 %
    of the labels of a segmentation render agree at the start pose); in a merged image a
    point seen from another view and hidden from the reference camera gets the surface
    the reference camera sees (the trunk turns about a vertical axis near the camera, so
    such points are rare). The world is static, so the rays may be cast at any state.
    """
    labels = np.full(len(cloud.points), -1, np.int64)
    ok = np.flatnonzero(cloud.valid)
    if len(ok) == 0:
        return labels
    cam = np.asarray(cloud.T_world_camera, float)[:3, 3]
    offset = cloud.points[ok] - cam
    dirs = offset / np.linalg.norm(offset, axis=1)[:, None]
    geom = np.full(len(ok), -1, np.int32)
    dist = np.full(len(ok), -1.0)
    scratch = mujoco.MjData(model)
    scratch.qpos[:] = data.qpos
    mujoco.mj_kinematics(model, scratch)
    mujoco.mj_multiRay(
        model,
        scratch,
        cam,
        np.ascontiguousarray(dirs).ravel(),
        None,
        1,
        -1,
        geom,
        dist,
        None,
        len(ok),
        50.0,
    )
    hit = cam + dirs * np.where(dist >= 0, dist, np.nan)[:, None]
    lab = label_points(hit, np.where(dist >= 0, geom, -1), faces)
    labels[ok] = lab
    return labels


def _scan(world, controller, config, rig, rng, name: str) -> LabelledFrame:
    faces = world_faces(world.model, world.data)
    # The sweep first, as the default (lidar-only) mission takes it, with no look-around
    # before it; then the stereo mission's look-around views, merged into one depth image.
    lidar_scan = stand_and_scan(world, controller, lidar=config.lidar, stereo=None, rng=rng)
    s = stand_and_scan(world, controller, lidar=None, stereo=rig, rng=rng)
    stereo_labels = _stereo_labels(world.model, world.data, s.clouds["stereo"], faces)
    return LabelledFrame(
        name=name,
        clouds={"lidar": lidar_scan.clouds["lidar"], "stereo": s.clouds["stereo"]},
        labels={"lidar": _lidar_labels(lidar_scan.sweep, faces), "stereo": stereo_labels},
        truth=world.stair_model,
        # Sole poses from the robot's kinematics, for the registered rows (as the mission).
        extra={"T_world_soles": np.stack([world.T_world_foot(s) for s in ("left", "right")])},
    )


def make_frames(
    config,
    num_frames: int,
    *,
    treads_per_stance: int = 2,
    progress: Callable[[str], None] | None = None,
) -> list[LabelledFrame]:
    """``num_frames`` labelled frames of ``config``'s scene (see the module docstring).

    Args:
        config: Resolved run config (:class:`sim.config.Config`); ``config.seed`` seeds
            the first cycle of stances, the next cycle uses ``seed + 1``, and so on.
        num_frames: Frames to produce (>= 1).
        treads_per_stance: Treads climbed between two frames of a cycle.
        progress: Called with one line per frame.
    """
    say = progress or (lambda _msg: None)
    frames: list[LabelledFrame] = []
    cycle = 0
    while len(frames) < num_frames:
        seed = config.seed + cycle
        rng = np.random.default_rng(seed)
        world = World(config.scene_spec, fall=config.fall)
        controller = WholeBodyController(world.model, config.climb.controller)
        num_treads = len(world.stair_model.treads)
        with StereoRig(world.model, config.stereo) as rig:
            tread = -1
            while len(frames) < num_frames:
                name = f"seed{seed}_start" if tread < 0 else f"seed{seed}_tread{tread}"
                frames.append(_scan(world, controller, config, rig, rng, name))
                say(f"frame {len(frames)}/{num_frames}: {name}")
                nxt = (0 if tread < 0 else tread + 1) + treads_per_stance - 1
                if nxt >= num_treads or world.failure() is not None:
                    break
                res = climb(
                    world, world.stair_model, config.climb, up_to_tread=nxt, controller=controller
                )
                if res.fell:
                    break
                tread = nxt
        cycle += 1
    return frames


__all__ = ["label_points", "make_frames", "world_faces"]
