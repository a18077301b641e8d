"""Point-cloud files: read PCD / PLY into a :class:`PointCloud`, write them back atomically.

PCD (ASCII, binary and LZF ``binary_compressed``) goes through ``pypcd4``, PLY (ASCII and
binary) through ``plyfile``; this module adds the checks those libraries leave out, so a
bad file gives one :class:`~models.errors.PointCloudError` line naming the file and the
problem instead of a library traceback (or, worse, silently fewer points).

Conventions:

- ``x y z`` fields are required; every other per-point field is returned in ``fields``
  as an array of shape (N,) (or (N, COUNT) for PCD fields with COUNT > 1), in the
  file's dtype.
- A PCD with HEIGHT > 1 becomes an organized cloud, ``shape=(HEIGHT, WIDTH)``; a PLY
  written by :func:`write_ply` keeps its organization in a ``comment stairclimb
  organized ROWS COLS`` header line.
- A point with any non-finite coordinate (NaN or +-inf) is a missing return: its row
  becomes all-NaN (the :class:`PointCloud` convention), keeping its place in the file.
- Sensor origins: per-point ``vp_x vp_y vp_z`` fields (PCL's ``PointWithViewpoint``)
  become ``cloud.origins``; otherwise a PCD ``VIEWPOINT`` other than the default
  ``0 0 0 1 0 0 0`` gives every point that origin; otherwise ``origins`` is None.
- Duplicate points (even a million identical ones) are legal and loaded as they are.
- Writes go to a temporary file in the target directory, then ``os.replace``: a failed
  write never leaves a half-written file behind.

The module is the entry point: :func:`read_cloud` picks the reader; PCD lives in
:mod:`perception.io_pcd`, PLY in :mod:`perception.io_ply`, what both share (column
conversion, :func:`atomic_open`) in :mod:`perception.io_common`. The writers and
:func:`atomic_open` are re-exported here.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from models.errors import PointCloudError
from perception.cloud import PointCloud
from perception.io_common import _one_line, atomic_open
from perception.io_pcd import PcdEncoding, _read_pcd, write_pcd
from perception.io_ply import _read_ply, write_ply


def read_cloud(path: str | os.PathLike) -> tuple[PointCloud, dict[str, np.ndarray]]:
    """Read a PCD or PLY file.

    The format is chosen by the file's first bytes (``ply`` magic) or, failing that, its
    extension; anything else is parsed as PCD.

    Args:
        path: File to read.

    Returns:
        ``(cloud, fields)``: the points (float64, NaN rows for non-finite points),
        organized when the file is, and every other per-point field by name.

    Raises:
        PointCloudError: The file is missing, unreadable, empty, truncated, has a
            malformed header, has no ``x y z`` fields, or cannot be decoded. The message
            names the file and the problem.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise PointCloudError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise PointCloudError(f"{path}: is a directory, not a point-cloud file") from None
    except OSError as e:
        raise PointCloudError(f"{path}: cannot read ({e.strerror or e})") from None
    if not raw.strip():
        raise PointCloudError(f"{path}: file is empty")
    is_ply = raw[:3] == b"ply" or path.suffix.lower() == ".ply"
    reader = _read_ply if is_ply else _read_pcd
    try:
        return reader(path, raw)
    except PointCloudError:
        raise
    except MemoryError:
        raise PointCloudError(f"{path}: too large to load into memory") from None
    except Exception as e:  # noqa: BLE001 - library errors become one clean line
        kind = "PLY" if is_ply else "PCD"
        raise PointCloudError(f"{path}: cannot decode {kind} data ({_one_line(e)})") from None


__all__ = ["PcdEncoding", "atomic_open", "read_cloud", "write_pcd", "write_ply"]
