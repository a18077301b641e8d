"""The bench's rows over segmenter seeds: config replacement and the summary's arithmetic."""

import pytest

from models.errors import ConfigError
from perception.benchmark_seeds import (
    evaluate_over_seeds,
    seed_of,
    seeded,
    summarize,
    with_seed,
)
from perception.planes.two_point_config import TwoPointConfig


def test_with_seed_replaces_only_the_seed():
    base = TwoPointConfig(num_vectors=5000)
    cfg = with_seed("two_point", base, 3)
    assert cfg.seed == 3 and cfg.num_vectors == 5000
    assert with_seed("two_point", None, 2) == TwoPointConfig(seed=2)
    assert seeded("ncuts") and seeded("ransac") and not seeded("scanline")
    with pytest.raises(ConfigError, match="seeded"):
        with_seed("scanline", None, 1)


def test_summarize_means_of_per_seed_means():
    rows = [
        {"depth_cm": [1.0, 0.5], "height_cm": None, "steps_found": 8, "false_steps": 0},
        {"depth_cm": [0.5, 0.2], "height_cm": [0.3, 0.1], "steps_found": 7, "false_steps": 1},
        {"depth_cm": [1.5, 0.9], "height_cm": [0.1, 0.0], "steps_found": 9, "false_steps": 0},
    ]
    for r in rows:
        r["planes_correct"] = 20
    s = summarize(rows, [0, 1, 2])
    assert s["seeds"] == [0, 1, 2]
    assert s["depth_cm"] == {
        "mean": 1.0,
        "min": 0.5,
        "max": 1.5,
        "seeds_with_value": 3,
        "per_seed": [1.0, 0.5, 1.5],
    }
    # a seed without a model does not count as zero error, and the row says it is left out
    assert s["height_cm"]["mean"] == pytest.approx(0.2) and s["height_cm"]["per_seed"][0] is None
    assert s["height_cm"]["seeds_with_value"] == 2
    assert s["width_cm"] is None
    assert s["steps_found"] == [8, 7, 9] and s["false_steps"] == [0, 1, 0]
    assert "registered" not in s


def test_bench_rejects_negative_seed_count(capsys):
    from scripts.cli import main

    assert main(["bench", "perception", "--segmenter-seeds", "-1", "--ppe", "none"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "error: --segmenter-seeds=-1 is invalid" in err[-1], err  # after argparse's usage


def test_known_seeds_are_not_run_again():
    """Seeds given as ``known`` (the bench's main row) are taken as they are: with every
    seed known, no frame is needed."""
    row = {"depth_cm": [0.8, 0.1], "steps_found": 3, "false_steps": 0, "planes_correct": 5}
    other = {**row, "depth_cm": [1.2, 0.3]}
    s = evaluate_over_seeds([], "two_point", "lidar", [0, 1], known={0: row, 1: other})
    assert s["depth_cm"]["per_seed"] == [0.8, 1.2] and s["depth_cm"]["mean"] == 1.0
    assert seed_of("two_point", None) == 0 and seed_of("ransac", with_seed("ransac", None, 7)) == 7
