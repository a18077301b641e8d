"""Run directories survive kills, runs are reproducible, and faults end in a verdict.

- A killed ``stairclimb climb`` leaves either a complete ``report.json`` or none, and the
  next run removes a stale report and the temp file of an interrupted atomic write.
- The same config and seed give the same ``report.json`` / ``results.jsonl`` records,
  apart from wall-clock fields.
- Slow: each fault experiment of ``docs/robustness.md`` reaches the top or reports a fall,
  within a bounded simulated time.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from scripts.cli import main

REPO = Path(__file__).resolve().parents[1]
WALL_KEYS = ("wall", "real_time_factor", "perception_ms")  # wall-clock fields (substrings)


def _strip_wall(obj):
    """``obj`` without the keys that measure wall-clock time."""
    if isinstance(obj, dict):
        return {k: _strip_wall(v) for k, v in obj.items() if not any(w in k for w in WALL_KEYS)}
    if isinstance(obj, list):
        return [_strip_wall(v) for v in obj]
    return obj


def _stairclimb() -> list[str]:
    exe = Path(sys.executable).with_name("stairclimb")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "scripts.cli"]


def _default_sigint() -> None:
    """In the child before exec: SIGINT back to its default action. A shell started without
    job control runs background commands with SIGINT ignored, and an ignored signal stays
    ignored across exec (Python then installs no KeyboardInterrupt handler): a test suite
    launched as ``nohup make test &`` would otherwise send its SIGINT to a run that
    ignores it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_climb(out: Path) -> subprocess.Popen:
    cmd = [*_stairclimb(), "climb", "--perception", "ground_truth", "--no-video", "--out", str(out)]
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.Popen(
        cmd,
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_default_sigint,
    )


def _wait_until_started(proc: subprocess.Popen, out: Path, timeout: float = 90.0) -> None:
    """Until the run has cleared the stale report (i.e. it is past its start-up)."""
    t0 = time.monotonic()
    while (out / "report.json").exists() or (out / ".report.json.k3x9q1").exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout, "climb did not start"
        time.sleep(0.1)


@pytest.mark.parametrize(
    "sig",
    [signal.SIGKILL, pytest.param(signal.SIGINT, marks=pytest.mark.slow)],
    ids=["KILL", "INT"],
)
def test_killed_run_leaves_no_report_and_next_run_cleans_temp_files(tmp_path, sig):
    out = tmp_path / "run"
    out.mkdir()
    (out / "report.json").write_text('{"reached_top": true}\n')  # stale, from an old run
    leftovers = [".report.json.k3x9q1", ".video-abc.mp4", ".scene.png.tmp.png"]
    leftovers += ["scans/.scan_01_lidar.pcd.x1.tmp", "scans/.scan_01_lidar_labels.npy.x2"]
    (out / "scans").mkdir()
    for name in leftovers:  # temp files of atomic writes killed in an old run
        (out / name).write_text("half")
    (out / ".keep_me").write_text("a user's dot-file is not ours to delete")
    proc = _start_climb(out)
    try:
        _wait_until_started(proc, out)
        time.sleep(3.0)  # climbing now (a ground-truth climb takes ~10 s of wall time)
        assert proc.poll() is None, "the run ended before it could be killed"
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    if sig == signal.SIGINT:
        assert proc.returncode == 130, err
        assert "interrupted" in err and "Traceback" not in err
    else:
        assert proc.returncode == -signal.SIGKILL
    names = sorted(str(p.relative_to(out)) for p in out.rglob("*"))
    assert "report.json" not in names, names
    assert not set(leftovers) & set(names), names
    assert ".keep_me" in names
    assert not [n for n in names if n.startswith(".report.json.")], names


def _climb_report(out: Path, *extra: str) -> dict:
    argv = ["climb", "--perception", "ground_truth", "--no-video", "--out", str(out), *extra]
    assert main(argv) == 0
    return json.loads((out / "report.json").read_text())


def test_ground_truth_climb_is_reproducible(tmp_path):
    a = _climb_report(tmp_path / "a", "--seed", "7")
    b = _climb_report(tmp_path / "b", "--seed", "7")
    assert a["reached_top"] and a["seed"] == 7
    assert _strip_wall(a) == _strip_wall(b)


def _sweep_records(tmp_path: Path, name: str) -> list[dict]:
    cfg = tmp_path / "sweep.yaml"
    cfg.write_text(
        "base:\n"
        "  perception: {sensor: ground_truth}\n"
        "  stairs: {straight_steps: 2}\n"
        "sweep:\n"
        "  num_steps: [3, 4]\n"
        "  rise: [0.08, 0.12]\n"
        "  turn_per_step_deg: [0.0, 15.0]\n"
        "  sensor: [ground_truth]\n"
    )
    out = tmp_path / name
    assert main(["sweep", "--config", str(cfg), "--n", "3", "--seed", "5", "--out", str(out)]) == 0
    lines = (out / "results.jsonl").read_text().splitlines()
    records = sorted((json.loads(line) for line in lines), key=lambda r: r["run"])
    assert [r["run"] for r in records] == [0, 1, 2]
    assert all("report" in r for r in records), [r.get("error") for r in records]
    return records


@pytest.mark.slow
def test_sweep_is_reproducible(tmp_path):
    a = _sweep_records(tmp_path, "a")
    b = _sweep_records(tmp_path, "b")
    assert _strip_wall(a) == _strip_wall(b)
    assert len({json.dumps(r["config"], sort_keys=True) for r in a}) == 3  # 3 distinct runs


FAULTS = {
    "push_side_20N": ["disturbance.force_n=20", "disturbance.direction_deg=90"],
    "push_forward_20N": ["disturbance.force_n=20", "disturbance.direction_deg=0"],
    "friction_0.5": ["robot.foot_friction=0.5"],
    "trunk_mass_+20%": ["robot.trunk_mass_scale=1.2"],
    "trunk_mass_-20%": ["robot.trunk_mass_scale=0.8"],
    "torque_limits_80%": ["robot.torque_limit_scale=0.8"],
}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(FAULTS))
def test_fault_ends_in_a_verdict(tmp_path, name):
    args = [x for item in FAULTS[name] for x in ("--set", item)]
    argv = ["climb", "--perception", "ground_truth", "--no-video", "--out", str(tmp_path), *args]
    rc = main(argv)
    report = json.loads((tmp_path / "report.json").read_text())
    assert rc == (0 if report["reached_top"] else 1)
    assert report["reached_top"] or (report["fell"] and report["reason"]), report["reason"]
    assert report["sim_time_s"] <= report["config"]["mission"]["time_limit_s"] + 60.0
