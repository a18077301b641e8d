"""PLY files (ASCII and binary): element-count checks, reading, writing vertices.

Decoding and encoding go through ``plyfile``; element counts are checked against the file
size before anything allocates, list properties on vertices are rejected, and an organized
cloud keeps its shape in a ``comment stairclimb organized ROWS COLS`` header line. The
conventions are in :mod:`perception.io` (which dispatches :func:`~perception.io.read_cloud`
here and re-exports :func:`write_ply`); shared helpers are in :mod:`perception.io_common`,
PCD in :mod:`perception.io_pcd`.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from models.errors import PointCloudError
from perception.cloud import PointCloud
from perception.io_common import _XYZ, _columns, _finish, _one_line, atomic_open

_ORGANIZED_COMMENT = re.compile(r"^stairclimb organized (\d+) (\d+)$")
_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2,
              "int16": 2, "uint16": 2, "int": 4, "uint": 4, "int32": 4, "uint32": 4,
              "float": 4, "float32": 4, "double": 8, "float64": 8}  # fmt: skip


def _check_ply_counts(path: Path, raw: bytes) -> None:
    """Reject element counts the file cannot possibly hold (before anything allocates)."""
    end = raw.find(b"end_header")
    if end < 0:
        raise PointCloudError(f"{path}: PLY header has no end_header line")
    try:
        lines = raw[:end].decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise PointCloudError(f"{path}: PLY header is not ASCII text") from None
    body = len(raw) - end
    binary = any(ln.split()[:2] in (["format", "binary_little_endian"],
                                    ["format", "binary_big_endian"]) for ln in lines)  # fmt: skip
    elements: list[list[int]] = []  # [count, min bytes per row]
    for ln in lines:
        words = ln.split()
        if words[:1] == ["element"] and len(words) == 3:
            try:
                elements.append([int(words[2]), 0])
            except ValueError:
                raise PointCloudError(f"{path}: PLY element count {words[2]!r}") from None
        elif words[:1] == ["property"] and len(words) >= 3 and elements:
            type_name = words[2] if words[1] == "list" else words[1]
            elements[-1][1] += _PLY_SIZES.get(type_name, 1) if binary else 2
    for count, row in elements:
        if count < 0 or count * max(row - (0 if binary else 1), 1) > body:
            raise PointCloudError(f"{path}: PLY declares {count} elements in {body} bytes")


def _read_ply(path: Path, raw: bytes) -> tuple[PointCloud, dict[str, np.ndarray]]:
    import plyfile

    _check_ply_counts(path, raw)
    try:
        ply = plyfile.PlyData.read(str(path), mmap="c")
    except plyfile.PlyParseError as e:
        raise PointCloudError(f"{path}: malformed PLY ({_one_line(e)})") from None
    if "vertex" not in ply:
        raise PointCloudError(f"{path}: PLY has no vertex element")
    vertex = ply["vertex"]
    names = [p.name for p in vertex.properties]
    missing = [n for n in _XYZ if n not in names]
    if missing:
        raise PointCloudError(
            f"{path}: unsupported field layout {' '.join(names)} (no {'/'.join(missing)} "
            "vertex property)"
        )
    data = vertex.data
    with np.errstate(all="ignore"):
        xyz = np.stack([np.asarray(data[n], dtype=np.float64) for n in _XYZ], axis=1)
    fields: dict[str, np.ndarray] = {}
    for p in vertex.properties:
        if p.name in _XYZ:
            continue
        if isinstance(p, plyfile.PlyListProperty):
            raise PointCloudError(f"{path}: unsupported list property {p.name} on vertices")
        fields[p.name] = np.array(data[p.name])
    shape = None
    for comment in ply.comments:
        m = _ORGANIZED_COMMENT.match(comment.strip())
        if m:
            shape = (int(m.group(1)), int(m.group(2)))
    if shape is not None and shape[0] * shape[1] != len(xyz):
        raise PointCloudError(f"{path}: organized comment {shape} does not match {len(xyz)} "
                              "vertices")  # fmt: skip
    del ply, vertex, data  # release the memory map
    return _finish(path, xyz, fields, shape, None)


def write_ply(
    path: str | os.PathLike,
    cloud: PointCloud,
    fields: Mapping[str, np.ndarray] | None = None,
    binary: bool = True,
    *,
    xyz_dtype: type = np.float32,
) -> None:
    """Write a PLY file of vertices (atomically).

    Args:
        path: Target file.
        cloud: The points; an organized cloud's shape goes into a ``comment stairclimb
            organized ROWS COLS`` line, per-point origins into ``vp_x vp_y vp_z``.
        fields: Extra per-point fields, arrays of shape (N,) (PLY has no multi-value
            scalar properties, and no 64-bit integers: those are rejected).
        binary: Little-endian binary (True) or ASCII.
        xyz_dtype: ``np.float32`` or ``np.float64`` for x y z.

    Raises:
        PointCloudError: Bad fields, or the file cannot be written.
    """
    import plyfile

    cols = _columns(cloud, fields, np.dtype(xyz_dtype))
    for name, arr in cols:
        if arr.ndim != 1:
            raise PointCloudError(f"PLY field {name!r} must have shape (N,), got {arr.shape}")
        if arr.dtype.itemsize == 8 and arr.dtype.kind in "iu":
            raise PointCloudError(f"PLY has no 64-bit integers (field {name!r}); cast it first")
    vertex = np.empty(len(cloud), dtype=[(name, arr.dtype.newbyteorder("<")) for name, arr in cols])
    for name, arr in cols:
        vertex[name] = arr
    comments = []
    if cloud.shape is not None:
        comments.append(f"stairclimb organized {cloud.shape[0]} {cloud.shape[1]}")
    element = plyfile.PlyElement.describe(vertex, "vertex")
    ply = plyfile.PlyData([element], text=not binary, byte_order="<", comments=comments)
    try:
        with atomic_open(path) as f:
            ply.write(f)
    except OSError as e:
        raise PointCloudError(f"{path}: cannot write ({e.strerror or e})") from None


__all__ = ["write_ply"]
