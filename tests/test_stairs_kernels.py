"""The stair reconstruction's compiled outline batches equal the numpy / plain-Python code
they replace, bit for bit (perception.stairs_kernels)."""

from __future__ import annotations

import numpy as np

from perception.stairs_kernels import monotone_chain, outline_edges


def _chain_reference(srt: list) -> list:
    """One half of Andrew's monotone chain over points sorted along x (the plain-Python
    chain the kernel replaced)."""
    out: list = []
    for p in srt:
        px, py = p
        while len(out) >= 2:
            (ox, oy), (ax, ay) = out[-2], out[-1]
            if (ax - ox) * (py - oy) - (ay - oy) * (px - ox) > 1e-15:
                break
            out.pop()
        out.append(p)
    return out


def _hull_reference(pts: np.ndarray) -> np.ndarray:
    srt = pts[np.lexsort((pts[:, 1], pts[:, 0]))].tolist()
    return np.array(_chain_reference(srt)[:-1] + _chain_reference(srt[::-1])[:-1])


def _random_point_sets(rng, count=300):
    for i in range(count):
        n = int(rng.integers(3, 65))
        pts = rng.normal(size=(n, 2)) * rng.uniform(0.01, 1.0, 2) + rng.uniform(-3, 3, 2)
        if i % 3 == 0:  # a grid: many collinear points and ties in x
            pts = np.round(pts * 20) / 20
        if i % 5 == 0:  # repeated points
            pts = np.concatenate([pts, pts[: n // 2]])
        yield pts


def test_monotone_chain_equals_the_python_chain():
    """Same hull vertices in the same order (exact) on random, gridded and repeated points."""
    rng = np.random.default_rng(0)
    for pts in _random_point_sets(rng):
        got = pts[monotone_chain(pts)]
        want = _hull_reference(pts)
        assert got.shape == want.shape
        assert got.tobytes() == want.tobytes()


def test_outline_edges_equal_the_numpy_batch():
    """Orientation flags, edges, lengths, normals and dents equal the numpy expressions
    (exact) on random convex and dented outlines, half of them clockwise."""
    rng = np.random.default_rng(1)
    polys = []
    for i, pts in enumerate(_random_point_sets(rng, 60)):
        poly = _hull_reference(pts)
        if len(poly) < 3:
            continue
        if i % 4 == 1:  # dent it: pull one vertex towards the centroid
            poly = poly.copy()
            poly[0] = 0.7 * poly[0] + 0.3 * poly.mean(axis=0)
        polys.append(poly[::-1] if i % 2 else poly)
    count = np.array([len(p) for p in polys])
    start = np.zeros(len(polys), dtype=np.intp)
    np.cumsum(count[:-1], out=start[1:])
    flip, E, length, N, dented = outline_edges(np.concatenate(polys), start, count)
    oriented = []
    for k, p in enumerate(polys):
        area = np.sum(p[:, 0] * np.roll(p, -1, 0)[:, 1] - np.roll(p, -1, 0)[:, 0] * p[:, 1])
        assert flip[k] == (area < 0)
        oriented.append(p[::-1] if area < 0 else p)
    V = np.concatenate(oriented)
    nxt = np.arange(1, len(V) + 1)
    nxt[start + count - 1] = start
    E_ref = V[nxt] - V
    length_ref = np.hypot(E_ref[:, 0], E_ref[:, 1])
    N_ref = np.column_stack([E_ref[:, 1] / length_ref, -E_ref[:, 0] / length_ref])
    En = E_ref[nxt]
    reflex = E_ref[:, 0] * En[:, 1] - E_ref[:, 1] * En[:, 0] < -1e-12 * length_ref * length_ref[nxt]
    assert E.tobytes() == E_ref.tobytes()
    assert length.tobytes() == length_ref.tobytes()
    assert N.tobytes() == N_ref.tobytes()
    np.testing.assert_array_equal(dented, np.logical_or.reduceat(reflex, start))
    assert dented.any() and not dented.all()


def _gaps_reference(V, N, start, count):
    """The numpy sorted support-vertex search the kernel replaced: (G, own)."""
    L, n = len(start), len(V)
    sup = N[:, 0] * V[:, 0] + N[:, 1] * V[:, 1]
    nxt = np.arange(1, n + 1)
    nxt[start + count - 1] = start
    two_pi = 2.0 * np.pi
    ang = np.arctan2(N[:, 1], N[:, 0]) % two_pi
    level = np.repeat(np.arange(L), count)
    key = level * 8.0 + ang
    order = np.argsort(key, kind="stable")
    phi = (ang + np.pi) % two_pi
    ps = np.argsort(phi, kind="stable")
    q = np.arange(L)[:, None] * 8.0 + phi[ps][None, :]
    pos = np.searchsorted(key[order], q.ravel(), side="right").reshape(L, n) - 1
    lo = start[:, None]
    pos = np.where(pos < lo, lo + count[:, None] - 1, pos)
    far = nxt[order][pos]
    proj = N[ps, 0] * V[:, 0][far] + N[ps, 1] * V[:, 1][far] - sup[ps]
    MT = np.empty((n, L))
    MT[ps] = proj.T
    return np.maximum.reduceat(MT, start, axis=0), -MT[np.arange(n), level], ang, phi


def test_support_gaps_equal_the_numpy_search():
    """Separations and own widths equal numpy's argsort / searchsorted version (exact) on
    random convex outlines, including axis-aligned boxes (equal normal angles across
    outlines, ties in the sorted search)."""
    from perception.stairs_kernels import support_gaps

    rng = np.random.default_rng(2)
    polys = []
    for i, pts in enumerate(_random_point_sets(rng, 40)):
        poly = _hull_reference(pts)
        if i % 4 == 0:  # a box
            (x0, y0), (x1, y1) = pts.min(axis=0), pts.max(axis=0)
            poly = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        if len(poly) >= 3:
            polys.append(poly)
    count = np.array([len(p) for p in polys])
    start = np.zeros(len(polys), dtype=np.intp)
    np.cumsum(count[:-1], out=start[1:])
    V = np.concatenate(polys)
    _, _, _, N, _ = outline_edges(V, start, count)
    G_ref, own_ref, ang, phi = _gaps_reference(V, N, start, count)
    G, own = support_gaps(V, N, ang, phi, start, count)
    assert G.tobytes() == G_ref.tobytes()
    assert own.tobytes() == own_ref.tobytes()
