"""Fusion: a landing that a later scan does not see again, with steps seen above it."""

import dataclasses

import numpy as np
from test_stairs import planes_for, spiral

from perception.fusion import fuse
from perception.stairs import reconstruct


def test_steps_above_an_unseen_landing_demote_it():
    """A partial view called tread 4 the landing; a later scan sees treads 6-8 only (not 4
    again): the steps above are kept and the old "landing" becomes a tread. Before, only a
    landing seen again was demoted, and the new steps were dropped as false (the pose05
    mission fell on such a model)."""
    truth = spiral("left")
    full = reconstruct(planes_for(truth))
    old = dataclasses.replace(
        full,
        treads=full.treads[:4],
        landing=dataclasses.replace(full.treads[4], is_landing=True),
    )
    new = dataclasses.replace(full, treads=full.treads[6:9], landing=None)
    fused = fuse(old, new)
    assert fused.landing is None
    assert len(fused.treads) == 8  # 0-4 from the first scan, 6-8 from the second
    # The new scan's top tread is kept where it saw it (same object geometry: 1e-12 m).
    np.testing.assert_allclose(fused.treads[-1].center, full.treads[8].center, atol=1e-12)
