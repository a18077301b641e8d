"""Bad input at the command line: exit 2, one line naming key, value and what is allowed.

Nothing may be simulated or written for bad input: the run directory must not even exist.
"""

import subprocess
import sys
from pathlib import Path

import pytest

from scripts.cli import main

REPO = Path(__file__).resolve().parents[1]

# (--set item, text the message must contain: key, value, allowed)
BAD_SETS = [
    ("stairs.bogus=1", ("stairs.bogus", "unknown key", "rise")),
    ("bogus.x=1", ("bogus", "unknown key", "stairs")),
    ("stairs.rise=abc", ("stairs.rise", "'abc'", "a number")),
    ("stairs.num_steps=2.5", ("stairs.num_steps", "2.5", "an integer")),
    ("stairs=3", ("stairs", "3", "a mapping")),
    ("stairs.rise=.nan", ("stairs.rise", "nan", "finite")),
    ("stairs.rise=.inf", ("stairs.rise", "inf", "finite")),
    ("stairs.rise=-1", ("stairs.rise", "-1", "(0.0, 0.25]")),
    ("stairs.turn_per_step_deg=45", ("stairs.turn_per_step_deg", "45", "45.0)")),
    ("stairs.going=0.15", ("stairs.going", "0.15", "[0.2, 0.6]")),  # foot is 0.2 m long
    ("lidar.fov_deg=0", ("lidar.fov_deg", "0", "(0.0, 360.0]")),
    ("seed=-1", ("seed", "-1", ">= 0")),
    ("walking.single_support_duration=-1", ("walking.single_support_duration", "-1", "[0.1")),
    ("disturbance.force_n=-5", ("disturbance.force_n", "-5", "(0.0,")),
    ("disturbance.bogus=1", ("disturbance.bogus", "unknown key", "force_n")),
    ("fusion.neighbour_tolerance=-0.05", ("fusion.neighbour_tolerance", "-0.05", ">= 0")),
    ("fusion.bogus=1", ("fusion.bogus", "unknown key", "neighbour_tolerance")),
    ("outliers.min_neighbours=0", ("outliers.min_neighbours", "0", "[1, 100]")),
    ("outliers.distance_floor=abc", ("outliers.distance_floor", "'abc'", "a number")),
    # contradictory settings
    ("fall.upright_tilt_deg=60", ("fall.upright_tilt_deg", "60", "fall.max_tilt_deg")),
    ("lidar.min_range=6", ("lidar.max_range", "5.6", "(6.0")),
    ("disturbance.at_time_s=2", ("disturbance.at_time_s", "2", "single_support=null")),
    ("disturbance.delay_s=1.5", ("disturbance.delay_s", "1.5", "single_support_duration")),
    ("perception.sensor=lidar", ("perception.sensor", "'lidar'", "--perception ground_truth")),
]


def _climb(tmp_path, *extra):
    out = tmp_path / "run"
    argv = ["climb", "--perception", "ground_truth", "--no-video", "--out", str(out), *extra]
    return main(argv), out


@pytest.mark.parametrize(("item", "expected"), BAD_SETS, ids=[s for s, _ in BAD_SETS])
def test_bad_set_is_one_line_and_simulates_nothing(tmp_path, capsys, item, expected):
    rc, out = _climb(tmp_path, "--set", item)
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("stairclimb climb: error: ")
    for text in expected:
        assert text in lines[0], (text, lines[0])
    assert "Traceback" not in err
    assert not out.exists(), "bad input must not create the run directory"


@pytest.mark.parametrize(
    ("yaml_text", "expected"),
    [
        ("stairs:\n  rise: 0.1\n  colour: red\n", ("stairs.colour", "unknown key")),
        ("stairs:\n  rise: [1, 2]\n", ("stairs.rise", "a number")),
        ("lidar:\n  fov_deg: .nan\n", ("lidar.fov_deg", "finite")),
        ("stairs: {rise: 0.1\n", ("--config", "valid YAML")),
        ("- just\n- a list\n", ("--config", "a YAML mapping")),
    ],
)
def test_bad_yaml_config(tmp_path, capsys, yaml_text, expected):
    path = tmp_path / "run.yaml"
    path.write_text(yaml_text)
    rc, out = _climb(tmp_path, "--config", str(path))
    err = capsys.readouterr().err
    assert rc == 2
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    for text in expected:
        assert text in last, (text, last)
    assert not out.exists()


def test_contradictory_seed(tmp_path, capsys):
    rc, out = _climb(tmp_path, "--seed", "3", "--set", "seed=4")
    err = capsys.readouterr().err
    assert rc == 2 and "seed=4" in err and "--seed 3" in err
    assert not out.exists()


@pytest.mark.parametrize(
    "argv",
    [["bogus"], [], ["sweep"], ["climb", "--perception", "magic"], ["climb", "--seed", "x"]],
    ids=["unknown-subcommand", "no-subcommand", "missing-out", "bad-choice", "bad-int"],
)
def test_cli_misuse_exits_2_with_usage(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: stairclimb")
    assert "error:" in err


def test_unwritable_out_dir_exits_2_with_usage(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    rc = main(["climb", "--perception", "ground_truth", "--out", str(blocker / "run")])
    err = capsys.readouterr().err
    assert rc == 2
    *usage, line = err.strip().splitlines()  # argparse's convention: usage, then one error line
    assert usage[0].startswith("usage: stairclimb climb "), err
    assert line.startswith("stairclimb climb: error: --out="), err
    assert "a writable directory" in line, err
    assert not list(tmp_path.glob("**/report.json"))


def test_console_script_prints_no_traceback(tmp_path):
    exe = Path(sys.executable).with_name("stairclimb")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "scripts.cli"]
    out = tmp_path / "run"
    proc = subprocess.run(
        [*cmd, "climb", "--set", "stairs.rise=-1", "--out", str(out)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "stairclimb climb: error: stairs.rise=-1.0 is invalid: must be a number in (0.0, 0.25]"
    ]
    assert not out.exists()


def test_fusion_and_outlier_sets_reach_the_run_config():
    """The sections the mission perceives with are reachable from ``--set``."""
    from sim.config import load_config

    config = load_config(None, ["fusion.neighbour_tolerance=0.05", "outliers.min_neighbours=3"])
    assert config.fusion.neighbour_tolerance == 0.05
    assert config.outliers.min_neighbours == 3
    assert config.to_dict()["fusion"]["neighbour_tolerance"] == 0.05  # report.json config
