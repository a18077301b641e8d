"""The benchmark's error rows of a randomized segmenter, over several of its seeds.

Two-point sampling, normalized cuts and the RANSAC baseline draw random samples from
their config's ``seed`` (:class:`numpy.random.Generator`); their Table I rows
(Oßwald et al. 2011, Sec. VII) on one seed are one draw. On the default staircase the
two-point lidar depth row spanned 0.90-1.37 cm over seeds 0-4 (at 54ce02f), so one seed can
meet or miss a target by luck. :func:`evaluate_over_seeds` reruns the scoring of
:func:`perception.benchmark.evaluate_frames` with each seed (accuracy only: one call per
frame, no timing) and reports, per error row, the mean over seeds of the per-seed means
with their range.
"""

from __future__ import annotations

import dataclasses
import importlib

from models.errors import ConfigError
from perception.metrics import ERROR_KEYS

SEEDED: dict[str, tuple[str, str]] = {
    "two_point": ("perception.planes.two_point_config", "TwoPointConfig"),
    "ncuts": ("perception.planes.ncuts", "NCutsConfig"),
    "ransac": ("perception.planes.ransac", "RansacConfig"),
}
"""Methods with a ``seed`` config field -> (module, config class)."""

ROWS = (*ERROR_KEYS, "width_cm_observable")
COUNTS = ("steps_found", "false_steps", "planes_correct")


def seeded(method: str) -> bool:
    """Whether ``method``'s result depends on its config's ``seed``."""
    return method in SEEDED


def _config(method: str, config):
    if method not in SEEDED:
        raise ConfigError("method", method, f"one of {sorted(SEEDED)} (seeded methods)")
    if config is None:
        module, name = SEEDED[method]
        config = getattr(importlib.import_module(module), name)()
    return config


def with_seed(method: str, config, seed: int):
    """``config`` (the method's defaults when None) with its ``seed`` replaced."""
    return dataclasses.replace(_config(method, config), seed=seed)


def seed_of(method: str, config) -> int:
    """The seed ``config`` (the method's defaults when None) runs with."""
    return _config(method, config).seed


def summarize(per_seed: list[dict], seeds: list[int]) -> dict:
    """Mean over seeds of each row's per-seed mean, its min and max, and the counts.

    Args:
        per_seed: One :func:`perception.benchmark.evaluate_frames` result per seed.
        seeds: The seeds, in the same order.

    Returns:
        ``seeds``; per error row ``{"mean": m, "min": a, "max": b, "seeds_with_value": n,
        "per_seed": [...]}``: the mean, min and max are over the ``n`` seeds whose row has a
        value (a seed that found no step has None in ``per_seed`` and is left out of them;
        the row is None when no seed has a value); per count the list over seeds; and
        ``registered``: the same for the rows after the sole registration, when present.
    """

    def rows(results: list[dict]) -> dict:
        out = {}
        for key in ROWS:
            means = [round(r[key][0], 3) if r.get(key) else None for r in results]
            got = [m for m in means if m is not None]
            out[key] = (
                {
                    "mean": round(sum(got) / len(got), 3),
                    "min": min(got),
                    "max": max(got),
                    "seeds_with_value": len(got),
                    "per_seed": means,
                }
                if got
                else None
            )
        return out

    out = {"seeds": list(seeds), **rows(per_seed)}
    for key in COUNTS:
        out[key] = [r[key] for r in per_seed]
    registered = [r["registered"] for r in per_seed if "registered" in r]
    if len(registered) == len(per_seed):
        out["registered"] = rows(registered)
    return out


def evaluate_over_seeds(
    frames, method: str, sensor: str, seeds: list[int], known: dict | None = None, **kwargs
) -> dict:
    """:func:`perception.benchmark.evaluate_frames` once per seed; :func:`summarize` of them.

    Args:
        frames: Labelled frames.
        method: A seeded project method (:data:`SEEDED`).
        sensor: Key of the frames' clouds.
        seeds: Seeds to run (e.g. ``[0, 1, 2, 3, 4]``).
        known: Results already measured, by seed (e.g. the bench's main row with the
            config's own seed, :func:`seed_of`); those seeds are not run again.
        **kwargs: ``perception``, ``stairs``, ``stereo_raw`` as for ``evaluate_frames``.
    """
    from perception.benchmark import choice_for, evaluate_frames

    if not seeds:
        raise ConfigError("seeds", seeds, "at least one seed")
    raw = bool(kwargs.get("stereo_raw", False))
    base = choice_for(method, sensor, perception=kwargs.get("perception"), stereo_raw=raw)
    known = known or {}
    per_seed = []
    for seed in seeds:
        if seed in known:
            per_seed.append(known[seed])
            continue
        choice = dataclasses.replace(base, config=with_seed(base.method, base.config, seed))
        per_seed.append(
            evaluate_frames(frames, method, sensor, choice=choice, warm_up=False, **kwargs)
        )
    return summarize(per_seed, seeds)


__all__ = ["SEEDED", "evaluate_over_seeds", "seed_of", "seeded", "summarize", "with_seed"]
