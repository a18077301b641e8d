"""``stairclimb scan``: one lidar sweep and one stereo capture at the start pose, perceived
by every segmenter and scored against the ground truth.

The stereo capture is the mission's: one frame per trunk view of ``stereo.scan_views_deg``
(:func:`sim.scanning.look_around`), merged into one wider depth image whose reference is
the last view; the PNGs show that reference frame, ``cloud_stereo`` is the merged cloud
(its intrinsics and shape are in ``sensors.json`` under ``stereo.merged``).

Writes into ``--out``: ``cloud_lidar.pcd/.ply`` and ``cloud_stereo.pcd/.ply`` (world
frame), ``range_image.png``, ``depth_stereo.png``, ``depth_truth.png``, ``left.png``,
``right.png``, ``sensors.json`` (per-line lidar poses, camera pose and intrinsics, the
resolved config), ``planes/<sensor>_<method>.json``, ``stair_model.json`` (from the
configured sensor and method), ``stair_models/<sensor>_<method>.json`` and
``metrics.json`` keyed ``"<sensor>/<method>"``.

Each cloud is perceived by each segmenter on the mission's call path
(:func:`sim.scan_perception.perceive_scan`, the config's perception settings with the
method replaced), without the lidar outlier filter, the support-plane registration or the
fusion: every segmenter is scored on the raw cloud of the one scan.
"""

from __future__ import annotations

import argparse

from scripts.common import add_config_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(parser)
    parser.add_argument("--seed", type=int, default=None, help="run seed (overrides seed=)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory")
    parser.add_argument(
        "--methods",
        default="all",
        help="comma-separated segmenters to evaluate, or 'all' (default)",
    )


def _png(path, image) -> None:
    import io

    import imageio.v3 as iio

    from scripts.common import write_atomic

    buf = io.BytesIO()
    iio.imwrite(buf, image, extension=".png")
    write_atomic(path, buf.getvalue())


def colorize(values, vmin=None, vmax=None):
    """Float image -> RGB uint8 (turbo colour map), NaN black."""
    import cv2
    import numpy as np

    v = np.asarray(values, float)
    ok = np.isfinite(v)
    if not ok.any():
        return np.zeros((*v.shape, 3), np.uint8)
    lo = np.nanmin(v) if vmin is None else vmin
    hi = np.nanmax(v) if vmax is None else vmax
    scaled = np.clip((np.nan_to_num(v, nan=lo) - lo) / max(hi - lo, 1e-9), 0, 1)
    rgb = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1]
    rgb[~ok] = 0
    return np.ascontiguousarray(rgb)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from models.errors import ConfigError
    from perception.io import write_pcd, write_ply
    from perception.metrics import stair_errors
    from perception.planes import METHODS
    from perception.range_image import range_image_ranges
    from perception.visibility import visible_surfaces
    from scripts.common import prepare_out_dir, write_json
    from sim.config import load_config
    from sim.controller import WholeBodyController
    from sim.scanning import stand_and_scan
    from sim.stereo import StereoRig
    from sim.world import World

    overrides = list(args.overrides) + ([f"seed={args.seed}"] if args.seed is not None else [])
    config = load_config(args.config, overrides)
    methods = sorted(METHODS) if args.methods == "all" else args.methods.split(",")
    for m in methods:
        if m not in METHODS:
            raise ConfigError("--methods", m, f"one of {sorted(METHODS)} or 'all'")
    out = prepare_out_dir(args.out)
    (out / "planes").mkdir(exist_ok=True)
    (out / "stair_models").mkdir(exist_ok=True)

    world = World(config.scene_spec, fall=config.fall)
    controller = WholeBodyController(world.model, config.controller)
    rng = np.random.default_rng(config.seed)
    with StereoRig(world.model, config.stereo) as rig:
        scan = stand_and_scan(world, controller, lidar=config.lidar, stereo=rig, rng=rng)
    if world.failure():
        print(f"warning: the robot {world.failure()} during the scan")

    sweep, frame = scan.sweep, scan.stereo
    merged = scan.clouds["stereo"]
    for sensor, cloud in scan.clouds.items():
        write_pcd(out / f"cloud_{sensor}.pcd", cloud)
        write_ply(out / f"cloud_{sensor}.ply", cloud)
    _png(out / "range_image.png", colorize(range_image_ranges(scan.clouds["lidar"]), 0.0, 5.6))
    far = float(np.nanmax(frame.gt_depth)) if np.isfinite(frame.gt_depth).any() else 5.0
    _png(out / "depth_stereo.png", colorize(frame.depth, 0.0, far))
    _png(out / "depth_truth.png", colorize(frame.gt_depth, 0.0, far))
    _png(out / "left.png", frame.left)
    _png(out / "right.png", frame.right)
    write_json(
        out / "sensors.json",
        {
            "lidar": {
                "lines": len(sweep),
                "beams": int(len(sweep.beam_angles)),
                "beam_angles_rad": sweep.beam_angles.tolist(),
                "timestamps_s": sweep.timestamps.tolist(),
                "pitch_reported_rad": sweep.pitches.tolist(),
                "T_world_lidar_reported": sweep.T_world_lidar.tolist(),
                "timings_s": sweep.timings,
            },
            "stereo": {
                "intrinsics_px": list(frame.intrinsics),
                "baseline_m": frame.baseline,
                "T_world_camera": frame.T_world_camera.tolist(),
                "timings_s": frame.timings,
                "views": [{"T_world_camera": f.T_world_camera.tolist()} for f in scan.stereo_views],
                "merged": {
                    "shape": list(merged.shape) if merged.shape else None,
                    "intrinsics_px": None
                    if merged.intrinsics is None
                    else [float(v) for v in merged.intrinsics],
                },
            },
            "config": config.to_dict(),
        },
    )

    truth = world.stair_model
    metrics, lines = {}, []
    for sensor, cloud in scan.clouds.items():
        visible = visible_surfaces(cloud, truth)
        for method in methods:
            res = _perceive_one(config, sensor, cloud, method)
            key = f"{sensor}/{method}"
            planes = res.segmentation.planes if res.segmentation else []
            write_json(
                out / "planes" / f"{sensor}_{method}.json",
                {"source": key, "planes": [p.to_dict() for p in planes], **res.summary()},
            )
            entry = {"steps_visible": len(visible), "runtime_ms": round(res.total_ms, 3)}
            if res.model is not None:
                write_json(out / "stair_models" / f"{sensor}_{method}.json", res.model.to_dict())
                err = stair_errors(res.model, truth, visible=visible, planes=planes)
                entry = {**err, **entry}
            else:
                entry.update(steps_found=0, false_steps=0, reason=res.reason)
            entry.update(planes=len(planes), segment_ms=round(res.segment_ms, 3))
            metrics[key] = entry
            if sensor == config.perception.sensor and method == config.perception.method_for(
                sensor
            ):
                if res.model is not None:
                    write_json(out / "stair_model.json", res.model.to_dict())
            lines.append(_line(key, entry))
    write_json(out / "metrics.json", metrics)
    print(
        f"scan at t={scan.time_s:.2f} s: {len(sweep)} lidar lines, "
        f"{int(scan.clouds['lidar'].valid.sum())} lidar points, "
        f"{int(scan.clouds['stereo'].valid.sum())} stereo points -> {out}"
    )
    print("\n".join(lines))
    return 0


def _perceive_one(config, sensor: str, cloud, method: str):
    """``cloud`` perceived with ``method`` on the mission's call path, unfused.

    :func:`sim.scan_perception.perceive_scan` with the run's perception settings (stairs,
    outlines, ``perception.scanline`` for the lidar, the stereo thresholds) and ``method``
    for ``sensor``; no outlier filter and no registration (no sole poses), so each
    segmenter is scored on the raw cloud. Returns the cloud's
    :class:`~perception.pipeline.PerceptionResult` (its model before any fusion).
    """
    import dataclasses

    from sim.scan_perception import perceive_scan

    scan = perceive_scan(
        {sensor: cloud},
        perception=dataclasses.replace(config.perception, method=method),
        outliers=None,
        fusion=config.fusion,
        T_world_soles=None,
        previous=None,
    )
    return scan.clouds[0].result


def _line(key: str, e: dict) -> str:
    def fmt(k):
        v = e.get(k)
        return f"{v[0]:5.2f}±{v[1]:4.2f}" if isinstance(v, list) and v[0] == v[0] else "   --    "

    return (
        f"{key:<22} steps {e.get('steps_found', 0):>2}/{e['steps_visible']:<2} "
        f"false {e.get('false_steps', 0):>2}  height {fmt('height_cm')} cm  "
        f"depth {fmt('depth_cm')} cm  width {fmt('width_cm')} cm  {e['runtime_ms']:8.1f} ms"
    )
