"""CPU time of scan-line grouping per call: ``python -m perception.planes.scanline_bench``.

Times :func:`perception.planes.scanline.segment` on organized clouds with
``time.process_time`` (CPU of the whole process, so it is not inflated by other
processes on a shared machine, unlike wall time) over ``--calls`` calls per cloud after one
warm-up call, and prints per cloud the valid points, planes found, median / p99 / min CPU
time and the median wall time; the first call of the process (loading the numba kernels
from their cache, or compiling them when there is no cache) is timed separately.

Clouds: ``--clouds FILE.npz ...`` (written by :func:`save_clouds`: ``points_<i>``,
``shape_<i>`` and optionally ``origins_<i>``), else the synthetic nodding-lidar staircase of
:mod:`perception.synthetic` with 1 cm range noise, plus the labelled PPE clouds of
``../shared/data/ppe`` when present. The simulated lidar frames of ``stairclimb bench
perception`` can be saved with (the simulator stays outside ``perception``)::

    MUJOCO_GL=egl python -c "from sim.bench_frames import make_frames; \\
    from sim.config import load_config; from perception.planes.scanline_bench import \\
    save_clouds; save_clouds('frames.npz', [f.clouds['lidar'] for f in \\
    make_frames(load_config(None, ['seed=0']), 4)])"
    python -m perception.planes.scanline_bench --clouds frames.npz --config lidar

``--config lidar`` uses the mission's tuned thresholds
(:data:`perception.pipeline.LIDAR_SCANLINE`), ``default`` the paper's.

Comparing two versions in a fresh process: glibc maps each large array afresh (its mmap
threshold rises only after a large block was freed), so that the kernels' per-call
allocations page-fault there, and not in ``stairclimb bench`` (whose process freed large
render buffers before). Allocate and free a 32 MB array first, or a cut in allocations
looks far better than it is: reusing the valid points' arrays from call to call saved
0.8 ms per sweep in a fresh process, 0.06 ms (within the noise) in the bench.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from perception.cloud import PointCloud

_DATA = Path(__file__).resolve().parents[3] / "shared" / "data"


def save_clouds(path: str | Path, clouds: list[PointCloud]) -> None:
    """Write organized clouds to one ``.npz`` file (see the module docstring)."""
    arrays = {}
    for i, cloud in enumerate(clouds):
        arrays[f"points_{i}"] = cloud.points
        arrays[f"shape_{i}"] = np.asarray(cloud.shape, np.int64)
        if cloud.origins is not None:
            arrays[f"origins_{i}"] = cloud.origins
    np.savez_compressed(path, **arrays)


def load_clouds(path: str | Path) -> list[PointCloud]:
    """Clouds written by :func:`save_clouds`."""
    with np.load(path) as f:
        out, i = [], 0
        while f"points_{i}" in f:
            origins = f[f"origins_{i}"] if f"origins_{i}" in f else None
            shape = tuple(int(v) for v in f[f"shape_{i}"])
            out.append(PointCloud(points=f[f"points_{i}"], shape=shape, origins=origins))
            i += 1
    return out


def _default_clouds() -> list[tuple[str, PointCloud]]:
    from perception.synthetic import nodding_lidar_scan, straight_stairs

    rng = np.random.default_rng(0)
    out = [("synthetic_noisy", nodding_lidar_scan(straight_stairs(), noise_sigma=0.01, rng=rng))]
    for name in ("test_100", "test_500"):
        path = _DATA / "ppe" / f"{name}.pcd"
        if path.exists():
            from perception.io import read_cloud

            out.append((f"ppe/{name}", read_cloud(path)[0]))
    return out


def time_calls(cloud: PointCloud, config, calls: int) -> dict:
    """CPU [ms] (median, p99, min) and wall [ms] (median) of ``calls`` calls after a warm-up."""
    from perception.planes.scanline import segment

    seg = segment(cloud, config)
    cpu, wall = [], []
    for _ in range(calls):
        c0, w0 = time.process_time(), time.perf_counter()
        segment(cloud, config)
        cpu.append((time.process_time() - c0) * 1e3)
        wall.append((time.perf_counter() - w0) * 1e3)
    return {
        "valid_points": int(cloud.valid.sum()),
        "planes": len(seg.planes),
        "cpu_median_ms": float(np.median(cpu)),
        "cpu_p99_ms": float(np.percentile(cpu, 99)),
        "cpu_min_ms": float(np.min(cpu)),
        "wall_median_ms": float(np.median(wall)),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--clouds", nargs="*", default=[], help=".npz files from save_clouds")
    p.add_argument("--calls", type=int, default=30, help="timed calls per cloud (>= 20 advised)")
    p.add_argument("--config", choices=("default", "lidar"), default="default")
    args = p.parse_args(argv)
    if args.calls < 1:
        p.error(f"--calls must be >= 1, got {args.calls}")
    t0, w0 = time.process_time(), time.perf_counter()
    from perception.planes.scanline import ScanlineConfig, segment

    config = ScanlineConfig()
    if args.config == "lidar":
        from perception.pipeline import LIDAR_SCANLINE as config
    clouds = [
        (f"{Path(f).stem}[{i}]", c) for f in args.clouds for i, c in enumerate(load_clouds(f))
    ]
    clouds = clouds or _default_clouds()
    segment(clouds[0][1], config)
    first_cpu, first_wall = time.process_time() - t0, time.perf_counter() - w0
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"scanline ({args.config} config), {args.calls} calls per cloud after a warm-up; "
        f"1-min load {load:.2f}, NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', '-')}"
    )
    print(
        f"first call incl. import and kernel load/compile: CPU {first_cpu:.2f} s, "
        f"wall {first_wall:.2f} s"
    )
    print(f"{'cloud':24s} {'valid':>7s} {'planes':>6s}  CPU ms: median    p99    min  wall med")
    medians = []
    for name, cloud in clouds:
        r = time_calls(cloud, config, args.calls)
        medians.append(r["cpu_median_ms"])
        print(
            f"{name:24s} {r['valid_points']:7d} {r['planes']:6d}  "
            f"{r['cpu_median_ms']:14.2f} {r['cpu_p99_ms']:6.2f} {r['cpu_min_ms']:6.2f} "
            f"{r['wall_median_ms']:9.2f}"
        )
    print(f"median of the clouds' CPU medians: {np.median(medians):.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
