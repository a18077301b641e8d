"""Benchmarks: face labelling by probes, the perception benchmark's JSON schema on one small
frame, Open3D peers on an exact synthetic staircase, and (slow) the climb benchmark."""

import json

import mujoco
import numpy as np
import pytest

from perception.benchmark import (
    PEERS,
    LabelledFrame,
    evaluate_frames,
    open3d_available,
    true_regions,
)
from perception.synthetic import nodding_lidar_scan, straight_stairs

_MJCF = """
<mujoco>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <geom name="block" type="box" pos="1 0 0.1" size="0.2 0.3 0.1"/>
    <geom name="post" type="cylinder" pos="-1 0 0.5" size="0.05 0.5"/>
  </worldbody>
</mujoco>
"""


def test_world_faces_label_probe_points():
    from sim.bench_frames import label_points, world_faces

    model = mujoco.MjModel.from_xml_string(_MJCF)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    faces = world_faces(model, data)
    floor, block, post = (model.geom(n).id for n in ("floor", "block", "post"))
    assert set(faces) == {floor, block}  # the cylinder has no planar face
    assert len(faces[floor]) == 1 and len(faces[block]) == 6
    pts = np.array(
        [
            [0.0, 0.0, 0.0],  # floor
            [1.05, 0.1, 0.2],  # block top
            [0.8, 0.0, 0.1],  # block -x side
            [1.0, 0.0, 0.15],  # inside the block, 5 cm from the top and the sides: none
            [-1.0, 0.0, 0.5],  # cylinder
        ]
    )
    gids = np.array([floor, block, block, block, post])
    labels = label_points(pts, gids, faces)
    top = faces[block][labels[1] % 1000]
    side = faces[block][labels[2] % 1000]
    np.testing.assert_allclose(top, [0, 0, 1, 0.2], atol=1e-9, err_msg="top face (n, d)")
    np.testing.assert_allclose(side, [-1, 0, 0, -0.8], atol=1e-9, err_msg="-x face (n, d)")
    assert labels[0] == 1000 * floor and labels[1] // 1000 == block
    assert labels[3] == -1 and labels[4] == -1


def test_true_regions_drop_small_and_invalid():
    labels = np.array([1] * 60 + [2] * 10 + [3] * 60)
    valid = np.ones(130, bool)
    valid[:20] = False  # 40 valid points left on face 1: below 50
    out = true_regions(labels, valid, min_points=50)
    assert set(np.unique(out)) == {-1, 3}


def _synthetic_frame() -> LabelledFrame:
    """Exact nodding scan of a 3-step box flight; labels from the box faces."""
    scene = straight_stairs(num_steps=3)
    cloud = nodding_lidar_scan(scene, pitches_deg=np.arange(10.0, 60.0, 1.0), step_deg=1.0)
    p = cloud.points
    # Face label: treads by height, risers by x, floor 0, -1 elsewhere (sides).
    lab = np.full(len(p), -1)
    ok = cloud.valid
    z, x = p[:, 2], p[:, 0]
    for i in range(3):
        lab[ok & (np.abs(z - 0.15 * (i + 1)) < 1e-6)] = 10 + i
        lab[ok & (np.abs(x - 0.30 * i) < 1e-6) & (z > 0.15 * i + 1e-6)] = 20 + i
    lab[ok & (np.abs(z) < 1e-6)] = 0
    return LabelledFrame(
        name="synthetic", clouds={"lidar": cloud}, labels={"lidar": lab}, truth=None
    )


@pytest.mark.skipif(bool(open3d_available()), reason="open3d not importable")
@pytest.mark.parametrize("peer", PEERS)
def test_open3d_peers_on_exact_stairs(peer):
    from perception.benchmark import evaluate_labelled_cloud

    frame = _synthetic_frame()
    cloud, labels = frame.clouds["lidar"], frame.labels["lidar"]
    r = evaluate_labelled_cloud(cloud, true_regions(labels, cloud.valid), peer)
    assert r["median_ms"] > 0 and r["cpu_median_ms"] >= 0
    assert r["planes_true"] == 7  # floor, 3 treads, 3 risers
    assert 1 <= r["planes_correct"] <= r["planes_true"]


def test_bench_perception_cli_one_small_frame(tmp_path):
    from scripts.cli import main

    out = tmp_path / "bench.json"
    argv = ["bench", "perception", "--frames", "1", "--methods", "scanline,ransac"]
    argv += ["--ppe", "none", "--segmenter-seeds", "2", "--json", str(out)]
    for s in ("stereo.width=160", "stereo.height=120", "lidar.nod_speed=0.4"):
        argv += ["--set", s]
    assert main(argv) == 0
    r = json.loads(out.read_text())
    assert {"cpu", "cores", "python", "numpy", "mujoco"} <= set(r["machine"])
    assert r["frames"] == 1
    assert set(r["results"]) == {
        f"{s}/{m}" for s in ("lidar", "stereo") for m in ("scanline", "ransac")
    }
    keys = {"median_ms", "p99_ms", "planes_true", "planes_correct", "height_cm", "width_cm"}
    keys |= {"depth_cm", "parallel_deg", "perpendicular_deg", "steps_found", "steps_visible"}
    keys |= {"false_steps"}
    for key, e in r["results"].items():
        assert keys <= set(e), key
        assert e["median_ms"] > 0 and e["p99_ms"] >= e["median_ms"], key
        assert 0 <= e["planes_correct"] <= e["planes_true"], key
        assert e["planes_true"] >= 3, key  # floor, a tread, a riser at least
        assert 0 <= e["steps_found"] <= e["steps_visible"] + e["false_steps"], key
    # scan-line grouping on the lidar finds a model with cm-level heights
    h = r["results"]["lidar/scanline"]["height_cm"]
    assert h is not None and h[0] < 3.0, h  # 3 cm: 10x the paper's 0.42 cm mean
    # ...and again after the mission's sole-based registration (frames carry the soles)
    reg = r["results"]["lidar/scanline"]["registered"]
    assert reg["frames"] == 1 and reg["steps_found"] >= 1, reg
    assert reg["height_cm"] is not None and reg["height_cm"][0] < 3.0, reg
    # ransac is seeded: seeds 0 and 1; seed 0 is the config's, so its entry is the row above
    # and only seed 1 runs again
    for sensor in ("lidar", "stereo"):
        row = r["results"][f"{sensor}/ransac"]
        over = row["over_seeds"]
        assert row["segmenter_seed"] == 0, sensor  # RansacConfig's default
        assert over["seeds"] == [0, 1]
        assert over["steps_found"][0] == row["steps_found"], sensor
        assert isinstance(over["steps_found"][1], int), sensor
        for key in ("height_cm", "depth_cm"):
            if row[key] is None:
                assert over[key] is None or over[key]["per_seed"][0] is None, (sensor, key)
                continue
            assert over[key]["per_seed"][0] == row[key][0], (sensor, key)
            assert over[key]["min"] <= over[key]["mean"] <= over[key]["max"], (sensor, key)
    assert "over_seeds" not in r["results"]["lidar/scanline"]  # deterministic
    assert r["results"]["lidar/scanline"]["segmenter_seed"] is None
    assert set(r["peers"]) == set(PEERS)
    for name, p in r["peers"].items():
        if "skipped" not in p:
            assert set(p) == {"lidar", "stereo"}, name
            assert p["lidar"]["planes_correct"] <= p["lidar"]["planes_true"]


@pytest.mark.slow
def test_climb_benchmark_ground_truth():
    import dataclasses

    from sim.bench_climb import climb_benchmark
    from sim.config import load_config

    cfg = load_config(None, [])
    cfg = dataclasses.replace(
        cfg, perception=dataclasses.replace(cfg.perception, sensor="ground_truth")
    )
    r = climb_benchmark(cfg)
    m, z = r["mission"], r["physics_zero_ctrl"]
    assert m["sim_s"] > 1.0 and m["physics_steps"] == z["physics_steps"]
    assert z["real_time_factor"] > m["real_time_factor"] > 0  # bare physics is faster
    assert r["physics_replay"]["physics_steps"] <= m["physics_steps"]


def test_evaluate_frames_rejects_zero_repeats():
    from models.errors import ConfigError

    with pytest.raises(ConfigError, match="repeats"):
        evaluate_frames([], "scanline", "lidar", repeats=0)


def test_choice_for_asks_the_pipeline():
    """The benchmark runs each method with perceive()'s choice (pipeline.segmenter_for)."""
    from perception.benchmark import choice_for
    from perception.pipeline import PerceptionConfig, segmenter_for

    pcfg = PerceptionConfig()
    for sensor in ("lidar", "stereo"):
        for method in ("scanline", "ncuts", "two_point", "auto"):
            assert choice_for(method, sensor, perception=pcfg) == segmenter_for(sensor, method)
    peer = choice_for(PEERS[0], "stereo")
    assert peer.depth_filter and peer.config is None and peer.method == PEERS[0]
    assert not choice_for(PEERS[0], "lidar").depth_filter
    raw = choice_for("auto", "stereo", stereo_raw=True)
    assert (raw.method, raw.config, raw.depth_filter) == ("ncuts", None, False)
