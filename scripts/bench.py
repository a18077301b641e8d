"""``stairclimb bench perception|climb``: measured benchmarks written as JSON.

``bench perception`` makes ``--frames`` labelled frames of the default staircase
(:func:`sim.bench_frames.make_frames`: the start pose, then stances every two treads up the
flight, climbed on the ground truth; further cycles with the next seeds), runs every
method on the lidar and stereo cloud of every frame (:mod:`perception.benchmark`), the
Open3D peers on the same clouds when Open3D imports, and every method on the labelled PPE
clouds ``../shared/data/ppe/test_{100,500}.pcd`` (Hoover scores at T = 0.8). On the lidar
the project's methods get the mission's segmenter config
(:func:`perception.pipeline.segmenter_for`: tuned scan-line
thresholds); on stereo every method, the peers included, runs on the pipeline's
block-median filtered depth image (:mod:`perception.depth_filter`) with its stereo
thresholds (``--stereo-raw``: full resolution, defaults); PPE gets each method's defaults.
The seeded methods (two-point, normalized cuts, RANSAC) are scored again with seeds
0..N-1 (``--segmenter-seeds``, :mod:`perception.benchmark_seeds`): each result then holds
``over_seeds``, the error rows' mean over seeds with their range, since one seed's rows
are one draw.

``bench climb`` runs a ground-truth mission and the default perceived mission, each timed
against bare ``mj_step`` physics of the same model (:mod:`sim.bench_climb`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from scripts.common import add_config_arguments

METHOD_NAMES = ("scanline", "two_point", "line_region", "ncuts", "ransac")
"""Same names as :data:`perception.planes.METHODS` (kept here so --help stays cheap)."""
SENSORS = ("lidar", "stereo")
PPE = ("test_100", "test_500")
_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="bench", metavar="BENCH", required=True)
    p = sub.add_parser("perception", help="segmenters x sensors on simulated + real clouds")
    add_config_arguments(p)
    p.add_argument("--frames", type=int, default=4, help="simulated frames (default 4)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first cycle of stances")
    p.add_argument("--json", metavar="FILE", help="write the results here")
    p.add_argument(
        "--methods", default="all", help=f"comma-separated of {','.join(METHOD_NAMES)} or all"
    )
    p.add_argument("--sensors", default="lidar,stereo", help="comma-separated of lidar,stereo")
    p.add_argument("--repeats", type=int, default=1, help="timed calls per frame and method")
    p.add_argument(
        "--ppe", default="test_100,test_500", help="PPE clouds to score (comma list or 'none')"
    )
    p.add_argument(
        "--segmenter-seeds",
        type=int,
        default=10,
        metavar="N",
        help="also score the seeded methods (two_point, ncuts, ransac) with seeds 0..N-1 "
        "and report the rows' mean over seeds (default 10; 0 skips)",
    )
    p.add_argument("--no-peers", action="store_true", help="skip the Open3D peers")
    p.add_argument(
        "--stereo-raw",
        action="store_true",
        help="segment full-resolution stereo clouds with each method's defaults "
        "(default: the pipeline's block-median depth filter and stereo thresholds)",
    )
    c = sub.add_parser("climb", help="mission real-time factor vs physics-only stepping")
    add_config_arguments(c)
    c.add_argument("--seed", type=int, default=0, help="run seed")
    c.add_argument("--json", metavar="FILE", help="write the results here")
    c.add_argument(
        "--perception",
        default="ground_truth,default",
        help="comma list of missions: 'ground_truth' and/or 'default' (the config's sensor)",
    )


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _choices(value: str, allowed: tuple[str, ...], name: str, *, allow_none=False) -> list[str]:
    from models.errors import ConfigError

    if value == "all":
        return list(allowed)
    if allow_none and value == "none":
        return []
    items = [v for v in value.split(",") if v]
    for v in items:
        if v not in allowed:
            raise ConfigError(name, v, f"one of {list(allowed)} or 'all'")
    return items


def _config(args):
    from sim.config import load_config

    return load_config(args.config, [*args.overrides, f"seed={args.seed}"])


def _ppe_cloud(name: str):
    import numpy as np

    from perception.io import read_cloud

    cloud, fields = read_cloud(_DATA / "ppe" / f"{name}.pcd")
    label = np.asarray(fields["intensity"]).astype(int)
    return cloud, np.where(label >= 10, label, -1)  # labels < 10 reserved (data README)


def run_perception(args) -> dict:
    import time

    from models.errors import ConfigError
    from perception import benchmark as pb
    from perception.benchmark_seeds import evaluate_over_seeds, seeded
    from sim.bench_frames import make_frames

    if args.frames < 1:
        raise ConfigError("--frames", args.frames, "at least 1")
    if args.segmenter_seeds < 0:
        raise ConfigError("--segmenter-seeds", args.segmenter_seeds, ">= 0")
    methods = _choices(args.methods, METHOD_NAMES, "--methods")
    sensors = _choices(args.sensors, SENSORS, "--sensors")
    ppe = _choices(args.ppe, PPE, "--ppe", allow_none=True)
    config = _config(args)
    machine = pb.machine_info()
    t0 = time.perf_counter()
    frames = make_frames(config, args.frames, progress=_say)
    frames_s = time.perf_counter() - t0
    skip = "--no-peers given" if args.no_peers else pb.open3d_available()
    results, peers = {}, {name: ({"skipped": skip} if skip else {}) for name in pb.PEERS}
    for sensor in sensors:
        for method in [*methods, *([] if skip else pb.PEERS)]:
            # As perceive() (perception.benchmark.choice_for), unless --stereo-raw.
            r = pb.evaluate_frames(
                frames,
                method,
                sensor,
                repeats=args.repeats,
                perception=config.perception,
                stereo_raw=args.stereo_raw,
            )
            (peers[method] if method in pb.PEERS else results)[
                sensor if method in pb.PEERS else f"{sensor}/{method}"
            ] = r
            _say(_line(f"{sensor}/{method}", r))
            if "registered" in r:
                _say(_line("  registered on the soles", {**r, **r["registered"]}))
            if method not in pb.PEERS and args.segmenter_seeds and seeded(method):
                seeds = list(range(args.segmenter_seeds))
                r["over_seeds"] = evaluate_over_seeds(
                    frames,
                    method,
                    sensor,
                    seeds,
                    known={r["segmenter_seed"]: dict(r)},  # the row above
                    perception=config.perception,
                    stereo_raw=args.stereo_raw,
                )
                _say(_seeds_line(r["over_seeds"]))
    ppe_out = {}
    for name in ppe:
        cloud, labels = _ppe_cloud(name)
        for method in [*methods, *([] if skip else pb.PEERS)]:
            r = pb.evaluate_labelled_cloud(cloud, labels, method, repeats=args.repeats)
            if method in pb.PEERS:
                peers[method][f"ppe/{name}"] = r
            else:
                ppe_out.setdefault(name, {})[method] = r
            _say(
                f"ppe/{name:<9} {method:<22} {r['planes_correct']:>3}/{r['planes_true']:<3} "
                f"correct  {r['median_ms']:9.1f} ms (cpu {r['cpu_median_ms']:9.1f})"
            )
    from perception.metrics import TABLE_I

    return {
        "command": "stairclimb " + " ".join(sys.argv[1:]),
        "machine": machine,
        "machine_after": {"load_avg_1_5_15": pb.machine_info()["load_avg_1_5_15"]},
        "frames": len(frames),
        "frame_names": [f.name for f in frames],
        "frames_wall_s": round(frames_s, 1),
        "repeats": args.repeats,
        "stereo": "raw full resolution" if args.stereo_raw else "pipeline depth filter",
        "results": results,
        "peers": peers,
        "ppe": ppe_out,
        "table_i": TABLE_I,
    }


def _line(key: str, r: dict) -> str:
    def fmt(k):
        v = r.get(k)
        return f"{v[0]:5.2f}" if v else "  -- "

    return (
        f"{key:<30} planes {r['planes_correct']:>3}/{r['planes_true']:<3} "
        f"steps {r['steps_found']:>2}/{r['steps_visible']:<2} false {r['false_steps']:>2} "
        f"h {fmt('height_cm')} w {fmt('width_cm')} (ends seen {fmt('width_cm_observable')}, "
        f"{r.get('width_unobservable', 0)} not) d {fmt('depth_cm')} cm "
        f"par {fmt('parallel_deg')} perp {fmt('perpendicular_deg')} deg "
        f"{r['median_ms']:8.1f} ms (cpu {r['cpu_median_ms']:8.1f}) "
        f"stairs cpu {r['stairs_cpu_median_ms']:.3f} ms"
    )


def _seeds_line(s: dict) -> str:
    seeds = s["seeds"]

    def fmt(k):
        v = s.get(k)
        if not v:
            return "  -- "
        part = "" if v["seeds_with_value"] == len(seeds) else f" [{v['seeds_with_value']} seeds]"
        return f"{v['mean']:5.2f} ({v['min']:.2f}-{v['max']:.2f}){part}"

    return (
        f"  mean over seeds {seeds[0]}-{seeds[-1]}: h {fmt('height_cm')} w {fmt('width_cm')} "
        f"d {fmt('depth_cm')} cm par {fmt('parallel_deg')} perp {fmt('perpendicular_deg')} deg"
    )


def run_climb(args) -> dict:
    import dataclasses

    from perception import benchmark as pb
    from sim.bench_climb import climb_benchmark

    modes = _choices(args.perception, ("ground_truth", "default"), "--perception")
    config = _config(args)
    out = {"command": "stairclimb " + " ".join(sys.argv[1:]), "machine": pb.machine_info()}
    for mode in modes:
        cfg = config
        if mode == "ground_truth":
            cfg = dataclasses.replace(
                config, perception=dataclasses.replace(config.perception, sensor="ground_truth")
            )
        r = climb_benchmark(cfg, progress=_say)
        out[mode] = r
        m, z, p = r["mission"], r["physics_zero_ctrl"], r["physics_replay"]
        _say(
            f"{mode}: {r['outcome']['reason']}; sim {m['sim_s']} s, mission RTF "
            f"{m['real_time_factor']} (cpu {m['cpu_real_time_factor']}), physics zero-ctrl RTF "
            f"{z['real_time_factor']}, replay RTF {p['real_time_factor']}"
        )
    out["machine_after"] = {"load_avg_1_5_15": pb.machine_info()["load_avg_1_5_15"]}
    return out


def run(args: argparse.Namespace) -> int:
    from scripts.common import write_json

    result = run_perception(args) if args.bench == "perception" else run_climb(args)
    if args.json:
        write_json(Path(args.json), result)
        _say(f"wrote {args.json}")
    return 0
