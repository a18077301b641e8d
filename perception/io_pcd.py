"""PCD files (ASCII, binary, LZF ``binary_compressed``): header checks, reading, writing.

Decoding and encoding go through ``pypcd4``; this module first checks the header and the
data size against each other (unknown or repeated keys, FIELDS/SIZE/TYPE/COUNT lengths,
WIDTH*HEIGHT = POINTS, truncated or implausibly compressed data), so a bad file gives one
:class:`~models.errors.PointCloudError` line. HEIGHT > 1 gives an organized cloud. The
conventions are in :mod:`perception.io` (which dispatches :func:`~perception.io.read_cloud`
here and re-exports :func:`write_pcd`); shared helpers are in :mod:`perception.io_common`,
PLY in :mod:`perception.io_ply`.
"""

from __future__ import annotations

import io
import os
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import Literal

import numpy as np

from models.errors import PointCloudError
from perception.cloud import PointCloud
from perception.io_common import _DEFAULT_VIEWPOINT, _XYZ, _columns, _finish, atomic_open

PcdEncoding = Literal["binary_compressed", "binary", "ascii"]

_PCD_KEYS = ("version", "fields", "size", "type", "count", "width", "height", "viewpoint",
             "points", "data")  # fmt: skip
_PCD_TYPES = {("F", 4), ("F", 8), ("U", 1), ("U", 2), ("U", 4), ("U", 8), ("I", 1), ("I", 2),
              ("I", 4), ("I", 8)}  # fmt: skip
_MAX_VALUES_PER_POINT = 4096  # Upper bound on the sum of COUNT in a PCD header (sanity).
_LZF_MAX_RATIO = 100  # LZF expands at most ~88x (264-byte back-references in 3 bytes).


def _pcd_header(path: Path, raw: bytes) -> tuple[dict[str, list[str]], int]:
    """Header entries (lower-case key -> values) and the byte offset of the data."""
    header: dict[str, list[str]] = {}
    pos = 0
    while "data" not in header:
        end = raw.find(b"\n", pos)
        if end < 0:
            raise PointCloudError(f"{path}: PCD header ends before its DATA line")
        try:
            line = raw[pos:end].decode("utf-8").strip()
        except UnicodeDecodeError:
            raise PointCloudError(
                f"{path}: PCD header is not text (byte offset {pos}); not a PCD file?"
            ) from None
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        key = key.lower()
        if key not in _PCD_KEYS:
            raise PointCloudError(f"{path}: unexpected PCD header line {line[:60]!r}")
        if key in header:
            raise PointCloudError(f"{path}: PCD header repeats {key.upper()}")
        header[key] = values
    return header, pos


def _header_ints(path: Path, header: dict[str, list[str]], key: str, n: int | None) -> list[int]:
    values = header.get(key)
    if values is None:
        raise PointCloudError(f"{path}: PCD header has no {key.upper()} line")
    try:
        ints = [int(v) for v in values]
    except ValueError:
        raise PointCloudError(f"{path}: PCD {key.upper()} must be integers, got {values}") from None
    if (n is not None and len(ints) != n) or not ints or min(ints) < 0:
        raise PointCloudError(f"{path}: PCD {key.upper()} {values} does not fit the FIELDS")
    return ints


def _read_pcd(path: Path, raw: bytes) -> tuple[PointCloud, dict[str, np.ndarray]]:
    import pypcd4

    header, data_start = _pcd_header(path, raw)
    names = header.get("fields")
    if not names:
        raise PointCloudError(f"{path}: PCD header has no FIELDS line; not a PCD file?")
    missing = [n for n in _XYZ if n not in names]
    if missing:
        raise PointCloudError(
            f"{path}: unsupported field layout {' '.join(names)} (no {'/'.join(missing)} field)"
        )
    if len(set(names)) != len(names):
        raise PointCloudError(f"{path}: PCD FIELDS repeat a name: {' '.join(names)}")
    n_fields = len(names)
    sizes = _header_ints(path, header, "size", n_fields)
    types = header.get("type", [])
    if len(types) != n_fields:
        raise PointCloudError(f"{path}: PCD TYPE {types} does not fit the FIELDS")
    counts = _header_ints(path, header, "count", n_fields) if "count" in header else [1] * n_fields
    for name, t, s, c in zip(names, types, sizes, counts, strict=True):
        if (t.upper(), s) not in _PCD_TYPES or c < 1:
            raise PointCloudError(f"{path}: PCD field {name} has unsupported TYPE {t} SIZE {s}")
    for name in _XYZ:
        i = names.index(name)
        if types[i].upper() != "F" or counts[i] != 1:
            raise PointCloudError(f"{path}: PCD field {name} must be one float, got TYPE "
                                  f"{types[i]} COUNT {counts[i]}")  # fmt: skip
    if sum(counts) > _MAX_VALUES_PER_POINT:
        raise PointCloudError(f"{path}: PCD COUNT totals {sum(counts)} values per point")
    (width,) = _header_ints(path, header, "width", 1)
    (height,) = _header_ints(path, header, "height", 1) if "height" in header else (1,)
    (n_points,) = _header_ints(path, header, "points", 1) if "points" in header else (width,)
    if width * height != n_points:
        raise PointCloudError(f"{path}: PCD WIDTH*HEIGHT = {width}*{height} != POINTS {n_points}")
    encoding = (header["data"] or [""])[0].lower()
    row_bytes = sum(s * c for s, c in zip(sizes, counts, strict=True))
    available = len(raw) - data_start
    if encoding == "binary":
        if available < n_points * row_bytes:
            raise PointCloudError(
                f"{path}: truncated binary data: {available} bytes for {n_points} points "
                f"of {row_bytes} bytes"
            )
    elif encoding in ("binary_compressed", "binaryscompressed"):
        if n_points > 0:
            if available < 8:
                raise PointCloudError(f"{path}: truncated binary_compressed data (no sizes)")
            compressed, uncompressed = struct.unpack("<II", raw[data_start : data_start + 8])
            if uncompressed != n_points * row_bytes:
                raise PointCloudError(
                    f"{path}: binary_compressed size {uncompressed} != {n_points} points "
                    f"of {row_bytes} bytes"
                )
            if compressed > available - 8:
                raise PointCloudError(
                    f"{path}: truncated binary_compressed data: {available - 8} of "
                    f"{compressed} bytes"
                )
            if uncompressed > _LZF_MAX_RATIO * compressed + 1024:
                raise PointCloudError(f"{path}: corrupt binary_compressed sizes")
    elif encoding == "ascii":
        if n_points > available:
            raise PointCloudError(f"{path}: truncated ascii data: {n_points} points declared "
                                  f"in {available} bytes")  # fmt: skip
    else:
        raise PointCloudError(f"{path}: unsupported PCD DATA encoding {encoding!r}")

    if encoding == "ascii":
        # pypcd4 splits on single spaces: normalize tabs, runs of spaces, CRLF, blank lines.
        rows = (b" ".join(line.split()) for line in raw[data_start:].splitlines())
        raw = raw[:data_start] + b"\n".join(r for r in rows if r) + b"\n"
    with np.errstate(all="ignore"):
        pcd = pypcd4.PointCloud.from_fileobj(io.BytesIO(raw))
    data = np.atleast_1d(pcd.pc_data)
    if len(data) != n_points:
        raise PointCloudError(f"{path}: truncated data: {len(data)} of {n_points} points")
    xyz = np.stack([np.asarray(data[n], dtype=np.float64) for n in _XYZ], axis=1)
    fields: dict[str, np.ndarray] = {}
    for name, count in zip(names, counts, strict=True):
        if name in _XYZ or name == "_":
            continue
        if count == 1:
            fields[name] = np.array(data[name])
        else:
            fields[name] = np.stack([np.array(data[f"{name}__{i:04d}"]) for i in range(count)], 1)
    shape = (height, width) if height > 1 else None
    try:
        viewpoint = tuple(float(v) for v in header.get("viewpoint", _DEFAULT_VIEWPOINT))
    except ValueError:
        raise PointCloudError(f"{path}: PCD VIEWPOINT is not numeric") from None
    if len(viewpoint) != 7:
        raise PointCloudError(f"{path}: PCD VIEWPOINT needs 7 numbers, got {len(viewpoint)}")
    return _finish(path, xyz, fields, shape, viewpoint)


def _uniform_origin(cloud: PointCloud) -> np.ndarray | None:
    if cloud.origins is None or len(cloud) == 0:
        return None
    first = cloud.origins[0]
    return first if np.all(cloud.origins == first) else None


def write_pcd(
    path: str | os.PathLike,
    cloud: PointCloud,
    fields: Mapping[str, np.ndarray] | None = None,
    encoding: PcdEncoding = "binary_compressed",
    *,
    xyz_dtype: type = np.float32,
) -> None:
    """Write a PCD file (atomically).

    Args:
        path: Target file.
        cloud: The points; organized clouds keep their (HEIGHT, WIDTH), NaN rows stay
            NaN; per-point origins are written as ``vp_x vp_y vp_z`` fields, and a uniform
            origin also as the header's VIEWPOINT.
        fields: Extra per-point fields, arrays of shape (N,) or (N, K) (K becomes COUNT).
        encoding: ``binary_compressed`` (LZF; pypcd4 falls back to ``binary`` when the
            data does not compress), ``binary`` or ``ascii``.
        xyz_dtype: ``np.float32`` (the PCL default) or ``np.float64`` for x y z.

    Raises:
        PointCloudError: Bad fields or encoding, or the file cannot be written.
    """
    import pypcd4

    if encoding not in ("binary_compressed", "binary", "ascii"):
        raise PointCloudError(f"encoding must be binary_compressed, binary or ascii, got "
                              f"{encoding!r}")  # fmt: skip
    xyz_dtype = np.dtype(xyz_dtype)
    if xyz_dtype not in (np.float32, np.float64):
        raise PointCloudError(f"xyz_dtype must be float32 or float64, got {xyz_dtype}")
    cols = _columns(cloud, fields, xyz_dtype)
    rows, width = cloud.shape if cloud.shape is not None else (1, len(cloud))
    origin = _uniform_origin(cloud)
    viewpoint = _DEFAULT_VIEWPOINT if origin is None else (*map(float, origin), 1.0, 0, 0, 0)
    metadata = pypcd4.MetaData(
        fields=tuple(name for name, _ in cols),
        size=tuple(arr.dtype.itemsize for _, arr in cols),
        type=tuple({"f": "F", "u": "U", "i": "I"}[arr.dtype.kind] for _, arr in cols),
        count=tuple(1 if arr.ndim == 1 else arr.shape[1] for _, arr in cols),
        points=len(cloud),
        width=width,
        height=rows,
        viewpoint=viewpoint,
    )
    pc_data = np.empty(len(cloud), dtype=metadata.build_dtype())
    for name, arr in cols:
        if arr.ndim == 1:
            pc_data[name] = arr
        else:
            for i in range(arr.shape[1]):
                pc_data[f"{name}__{i:04d}"] = arr[:, i]
    pc = pypcd4.PointCloud(metadata, pc_data)
    try:
        with atomic_open(path) as f:
            pc.save(f, encoding=pypcd4.Encoding(encoding))
    except OSError as e:
        raise PointCloudError(f"{path}: cannot write ({e.strerror or e})") from None


__all__ = ["PcdEncoding", "write_pcd"]
