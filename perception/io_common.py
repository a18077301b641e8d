"""What the PCD and PLY modules share: file columns <-> :class:`PointCloud`, atomic writes.

Holds the conversion of a file's decoded columns into a :class:`PointCloud` (NaN rows for
non-finite points, origins from ``vp_x vp_y vp_z`` or a non-default viewpoint), the
inverse (a cloud and its extra fields as named columns to write), :func:`atomic_open`
(temporary file, fsync, ``os.replace``) and the one-line rendering of library errors. The
file conventions are listed in :mod:`perception.io` (the entry point: :func:`read_cloud`
and the re-exported writers); the formats themselves live in :mod:`perception.io_pcd` and
:mod:`perception.io_ply`.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import BinaryIO

import numpy as np

from models.errors import PointCloudError
from perception.cloud import PointCloud

_XYZ = ("x", "y", "z")
_VP = ("vp_x", "vp_y", "vp_z")
_DEFAULT_VIEWPOINT = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    return text if len(text) <= 200 else text[:197] + "..."


def _finish(
    path: Path,
    xyz: np.ndarray,
    fields: dict[str, np.ndarray],
    shape: tuple[int, int] | None,
    viewpoint: tuple[float, ...] | None,
) -> tuple[PointCloud, dict[str, np.ndarray]]:
    """Common tail of both readers: NaN-ify invalid rows, origins, organization."""
    points = np.array(xyz, dtype=np.float64)
    points[~np.all(np.isfinite(points), axis=1)] = np.nan
    origins = None
    if all(name in fields for name in _VP):
        origins = np.stack([np.asarray(fields.pop(n), dtype=np.float64) for n in _VP], axis=1)
    elif viewpoint is not None and tuple(viewpoint) != _DEFAULT_VIEWPOINT:
        origins = np.broadcast_to(np.asarray(viewpoint[:3], dtype=np.float64), points.shape)
        origins = origins.copy()
    try:
        cloud = PointCloud(points=points, shape=shape, origins=origins)
    except PointCloudError as e:
        raise PointCloudError(f"{path}: {e}") from None
    return cloud, fields


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike) -> Iterator[BinaryIO]:
    """Open ``path`` for binary writing so that it appears complete or not at all.

    Writes to a temporary file in the same directory, fsyncs it and ``os.replace``-s it
    over ``path`` when the block exits without an exception; on an exception the
    temporary file is removed and ``path`` is untouched.

    Raises:
        OSError: The directory is missing or not writable (callers turn this into their
            own error type).
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w+b") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the usual file mode
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _columns(
    cloud: PointCloud, fields: Mapping[str, np.ndarray] | None, xyz_dtype: np.dtype
) -> list[tuple[str, np.ndarray]]:
    """Named per-point columns to write: x y z, the extra fields, then vp_x vp_y vp_z."""
    n = len(cloud)
    cols = [(name, cloud.points[:, i].astype(xyz_dtype)) for i, name in enumerate(_XYZ)]
    for name, values in (fields or {}).items():
        if name in _XYZ or name in _VP:
            raise PointCloudError(f"field name {name!r} is reserved (x y z, vp_x vp_y vp_z)")
        if not name or any(c.isspace() for c in name) or not name.isascii():
            raise PointCloudError(f"field name {name!r} must be non-empty ASCII without spaces")
        arr = np.asarray(values)
        if arr.dtype == np.bool_:
            arr = arr.astype(np.uint8)
        if len(arr) != n or arr.ndim not in (1, 2):
            raise PointCloudError(f"field {name!r} has shape {arr.shape}, expected ({n},) or "
                                  f"({n}, K)")  # fmt: skip
        if arr.dtype.kind not in "iuf" or arr.dtype.itemsize not in (1, 2, 4, 8):
            raise PointCloudError(f"field {name!r} has unsupported dtype {arr.dtype}")
        if arr.dtype == np.float16:
            arr = arr.astype(np.float32)
        cols.append((name, arr))
    if cloud.origins is not None:
        cols += [(name, cloud.origins[:, i].astype(xyz_dtype)) for i, name in enumerate(_VP)]
    return cols


__all__ = ["atomic_open"]
