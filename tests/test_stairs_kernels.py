"""The stair reconstruction's compiled batches equal the numpy / plain-Python code they
replace, bit for bit (perception.stairs_kernels, stairs_level_kernels, stairs_edge_kernels)."""

from __future__ import annotations

import numpy as np

from perception.stairs_kernels import monotone_chain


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


def _numpy_edges(V, start, count):
    """The numpy batch the kernel replaced: edges, lengths, normals, reflex per vertex."""
    nxt = np.arange(1, len(V) + 1)
    nxt[start + count - 1] = start
    E = V[nxt] - V
    length = np.hypot(E[:, 0], E[:, 1])
    N = np.column_stack([E[:, 1] / length, -E[:, 0] / length])
    En = E[nxt]
    reflex = E[:, 0] * En[:, 1] - E[:, 1] * En[:, 0] < -1e-12 * length * length[nxt]
    return E, length, N, reflex


def _batch(polys):
    count = np.array([len(p) for p in polys])
    start = np.zeros(len(polys), dtype=np.intp)
    np.cumsum(count[:-1], out=start[1:])
    return np.concatenate(polys), start, count


def _outlines(rng, dent_every):
    polys = []
    for i, pts in enumerate(_random_point_sets(rng, 60)):
        poly = _hull_reference(pts)
        if len(poly) < 3:
            continue
        if dent_every and i % dent_every == 1:  # dent it: pull a vertex towards the centroid
            poly = poly.copy()
            poly[0] = 0.7 * poly[0] + 0.3 * poly.mean(axis=0)
        polys.append(poly[::-1] if i % 2 else poly)
    return polys


def _oriented(polys):
    out = []
    for p in polys:
        area = np.sum(p[:, 0] * np.roll(p, -1, 0)[:, 1] - np.roll(p, -1, 0)[:, 0] * p[:, 1])
        out.append(p[::-1] if area < 0 else p)
    return out


def _unpacked(result):
    """prepare_batch's packed arrays as (status, flip, dented, fixed, O, start2, count2,
    length, N)."""
    status, ints, geom = result
    flip, dented, fixed, start2, count2 = ints.T
    return status, flip, dented, fixed, geom[:, 0:2], start2, count2, geom[:, 4], geom[:, 2:4]


def test_prepare_batch_equals_the_numpy_batch():
    """Convex outlines, half clockwise: orientation flags, edges, lengths and normals equal
    the numpy expressions (exact), nothing hulled."""
    from perception.stairs_kernels import PREPARED, prepare_batch

    polys = _outlines(np.random.default_rng(1), 0)
    V, start, count = _batch(polys)
    status, flip, dented, fixed, O, start2, count2, length, N = _unpacked(
        prepare_batch(V, start, count, 64)
    )
    assert status == PREPARED and not dented.any() and not fixed.any()
    oriented = _oriented(polys)
    reversed_ = [o is not p for o, p in zip(oriented, polys, strict=True)]
    np.testing.assert_array_equal(flip.astype(bool), reversed_)
    assert flip.any() and not flip.all()
    V_ref = np.concatenate(oriented)
    _, length_ref, N_ref, reflex = _numpy_edges(V_ref, start, count)
    assert not reflex.any()
    for got, want in ((O, V_ref), (length, length_ref), (N, N_ref)):
        assert got.tobytes() == want.tobytes()


def test_prepare_batch_hulls_dented_outlines_as_the_python_pass():
    """Dented outlines are found as numpy's reflex test finds them and replaced by their
    monotone-chain hulls; the second pass's edges equal numpy's on the result (exact)."""
    from perception.stairs_kernels import NOT_HULLED, PREPARED, prepare_batch

    polys = _outlines(np.random.default_rng(4), 4)
    V, start, count = _batch(polys)
    status, flip, dented, fixed, O, start2, count2, length, N = _unpacked(
        prepare_batch(V, start, count, 64)
    )
    oriented = _oriented(polys)
    reflex = _numpy_edges(np.concatenate(oriented), start, count)[3]
    np.testing.assert_array_equal(dented.astype(bool), np.logical_or.reduceat(reflex, start))
    assert status == PREPARED and dented.any() and not dented.all()
    final = [_hull_reference(o) if d else o for o, d in zip(oriented, dented.tolist(), strict=True)]
    np.testing.assert_array_equal(fixed, dented)
    np.testing.assert_array_equal(count2, [len(f) for f in final])
    V_ref = np.concatenate(final)
    _, length_ref, N_ref, _ = _numpy_edges(V_ref, start2, count2)
    for got, want in ((O, V_ref), (length, length_ref), (N, N_ref)):
        assert got.tobytes() == want.tobytes()
    # Without hulling in the kernel (hull_max -1) the dents are reported to the caller.
    assert prepare_batch(V, start, count, -1)[0] == NOT_HULLED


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
    """Gaps and own extents equal numpy's argsort / searchsorted version (exact) on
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
    N = _numpy_edges(V, start, count)[2]
    G_ref, own_ref, ang, phi = _gaps_reference(V, N, start, count)
    out = support_gaps(V, N, np.arctan2(N[:, 1], N[:, 0]), start, count)
    G, narrow, longest = out[: len(polys)], out[len(polys)], out[len(polys) + 1]
    assert G.tobytes() == np.maximum(G_ref, G_ref.T).tobytes()
    assert narrow.tobytes() == np.minimum.reduceat(own_ref, start).tobytes()
    assert longest.tobytes() == np.maximum.reduceat(own_ref, start).tobytes()


def test_gaps_from_the_prepared_batch_equal_gaps_from_the_levels():
    """gaps_and_extents on prepare_outlines' concatenated batch equals it on the levels'
    own outlines and normals (exact), with clockwise and dented outlines in the batch."""
    from perception.planes.base import make_plane
    from perception.stairs_outline import Level, gaps_and_extents, prepare_outlines

    polys = _outlines(np.random.default_rng(5), 4)
    levels = []
    for p in polys:
        poly = np.column_stack([p, np.zeros(len(p))])
        levels.append(Level([make_plane(poly, np.arange(len(poly)))]))
        levels[-1].poly = p
    batch = prepare_outlines(levels)
    assert batch is not None
    for a, b in zip(gaps_and_extents(levels, batch), gaps_and_extents(levels), strict=True):
        assert a.tobytes() == b.tobytes()
    assert prepare_outlines(levels) is None  # all prepared already


def test_riser_kernels_equal_the_numpy_and_python_code():
    """Heights test and extents of random vertical polygons equal numpy's reduceat batch
    and the plain-Python loop the kernels replaced (exact)."""
    import math

    from perception.stairs_edge_kernels import riser_extents, riser_heights

    rng = np.random.default_rng(6)
    polys = []
    for _ in range(40):
        n = int(rng.integers(3, 25))
        t = rng.uniform(-0.5, 0.5, n)
        yaw = rng.uniform(-np.pi, np.pi)
        z = np.round(rng.uniform(0.0, 0.5, n), 2)  # ties at the top and the bottom
        polys.append(np.column_stack([np.cos(yaw) * t, np.sin(yaw) * t, z]))
    V, start, count = _batch(polys)
    heights = [0.1, 0.25, 0.4]
    z, keep = riser_heights(V, start, count, np.array(heights), 0.4, 0.05)
    z0, z1 = z[:, 0].copy(), z[:, 1].copy()
    ok = np.zeros(len(polys), dtype=bool)
    ok[keep] = True
    np.testing.assert_array_equal(np.diff(keep) > 0, True)  # ascending, as flatnonzero
    z0_ref = np.minimum.reduceat(V[:, 2], start)
    z1_ref = np.maximum.reduceat(V[:, 2], start)
    near = np.abs(z1_ref[:, None] - np.asarray(heights)[None, :]).min(axis=1) <= 0.05
    np.testing.assert_array_equal(ok, (z1_ref - z0_ref <= 0.4) & near)
    assert z0.tobytes() == z0_ref.tobytes() and z1.tobytes() == z1_ref.tobytes()
    assert ok.any() and not ok.all()
    normals = rng.normal(size=(len(polys), 2))
    px, py, want = [], [], []
    for k, (nx, ny) in enumerate(normals.tolist()):
        h = math.hypot(nx, ny)
        px.append(-ny / h)
        py.append(nx / h)
        t_all, t_top, t_bot = [], [], []
        for x, y, zz in polys[k].tolist():
            t = px[-1] * x + py[-1] * y
            t_all.append(t)
            if zz >= float(z1[k]) - 0.05:
                t_top.append(t)
            if zz <= float(z0[k]) + 0.05:
                t_bot.append(t)
        want.append([min(t_all), max(t_all), min(t_top), max(t_top), min(t_bot), max(t_bot)])
    got = riser_extents(V, start, count, np.arange(len(polys)), np.array(px), np.array(py), z, 0.05)
    assert got.tolist() == want
    sub = riser_extents(V, start, count, keep, np.array(px)[keep], np.array(py)[keep], z, 0.05)
    assert sub.tolist() == [want[k] for k in keep.tolist()]


def _band_reference(pts, nx, ny, c, band):
    t, far = [], -np.inf
    for x, y in pts.tolist():
        s = nx * x + ny * y - c
        if -band <= s <= band:
            t.append(nx * y - ny * x)
        if s > far:
            far = s
    every = [nx * y - ny * x for x, y in pts.tolist()]
    return t, every, far


def test_band_extent_equals_the_python_loop():
    """Band extents, all-vertex extents and the farthest distance equal the plain-Python
    loop the kernel replaced (exact), with and without vertices in the band, on
    contiguous, reversed and sliced outlines."""
    from perception.stairs_edge_kernels import band_extent

    rng = np.random.default_rng(7)
    seen_empty = seen_band = 0
    for pts in _random_point_sets(rng, 100):
        poly = _hull_reference(pts)
        for view in (poly, poly[::-1], np.column_stack([poly, poly[:, :1]])[:, :2]):
            a = rng.uniform(-np.pi, np.pi)
            nx, ny = float(np.cos(a)), float(np.sin(a))
            c = float(view[0] @ [nx, ny]) + float(rng.uniform(-0.3, 0.3))
            found, t0, t1, a0, a1, far = band_extent(view, nx, ny, c, 0.05)
            t, every, far_ref = _band_reference(view, nx, ny, c, 0.05)
            assert found == bool(t) and far == far_ref
            assert (a0, a1) == (min(every), max(every))
            if t:
                assert (t0, t1) == (min(t), max(t))
                seen_band += 1
            else:
                seen_empty += 1
    assert seen_empty and seen_band


def _edge_reference(P, line, riser, band):
    """The Python of stairs_edges.edge_segment before bounded_edge (riser: its xy line
    and its top or bottom extent, or None)."""
    from perception.stairs_edge_kernels import band_extent

    nx, ny, c = line
    found, t0, t1, a0, a1, far = band_extent(P, nx, ny, c, 0.05)
    if riser is not None:
        (rnx, rny, rc), (r0, r1) = riser
        d = (-ny, nx)
        bx, by = rnx * rc, rny * rc
        e0 = (bx - rny * r0) * d[0] + (by + rnx * r0) * d[1]
        e1 = (bx - rny * r1) * d[0] + (by + rnx * r1) * d[1]
        t0, t1 = (min(t0, e0, e1), max(t1, e0, e1)) if found else (min(e0, e1), max(e0, e1))
    elif not found:
        t0, t1 = a0, a1
    return (nx * c - ny * t0, ny * c + nx * t0, nx * c - ny * t1, ny * c + nx * t1, far)


def test_bounded_edge_equals_the_python_segment():
    """Edge segments with and without a riser, with and without vertices in the band,
    equal the Python they replaced (exact), on contiguous and sliced outlines."""
    from perception.stairs_edge_kernels import bounded_edge

    rng = np.random.default_rng(12)
    seen = set()
    for pts in _random_point_sets(rng, 100):
        poly = _hull_reference(pts)
        for view in (poly, np.column_stack([poly, poly[:, :1]])[:, :2]):
            a, b = rng.uniform(-np.pi, np.pi, 2)
            nx, ny = float(np.cos(a)), float(np.sin(a))
            c = float(view[0] @ [nx, ny]) + float(rng.uniform(-0.3, 0.3))
            riser = (
                (float(np.cos(b)), float(np.sin(b)), float(rng.normal())),
                tuple(sorted(rng.normal(size=2).tolist())),
            )
            for r in (None, riser):
                ref = _edge_reference(view, (nx, ny, c), r, 0.05)
                if r is None:
                    got = bounded_edge(view, nx, ny, c, 0.05, False, 0.0, 0.0, 0.0, 0.0, 0.0)
                else:
                    got = bounded_edge(view, nx, ny, c, 0.05, True, *r[0], *r[1])
                np.testing.assert_array_equal(got, ref)  # exact, NaN included
                seen.add((r is None, bool(np.isfinite(ref[0]))))
    assert (False, True) in seen and (True, True) in seen


def test_support_offset_equals_python_max():
    """The supporting line's offset equals the plain-Python ``max`` of the list the kernel
    replaced (exact) on contiguous, reversed and sliced outlines, with Python's NaN
    behaviour (a leading NaN stays, a later one is passed over)."""
    from perception.stairs_edge_kernels import support_offset

    rng = np.random.default_rng(11)
    for pts in _random_point_sets(rng, 100):
        poly = _hull_reference(pts)
        for view in (poly, poly[::-1], np.column_stack([poly, poly[:, :1]])[:, :2]):
            a = rng.uniform(-np.pi, np.pi)
            nx, ny = float(np.cos(a)), float(np.sin(a))
            ref = max([nx * x + ny * y for x, y in view.tolist()])
            assert support_offset(view, nx, ny) == ref
    pts = np.array([[np.nan, 0.0], [1.0, 2.0], [3.0, -1.0]])
    assert np.isnan(support_offset(pts, 0.6, 0.8))
    assert support_offset(pts[::-1], 0.6, 0.8) == max(0.6 * 3.0 - 0.8, 0.6 + 1.6)
    assert np.isnan(support_offset(np.empty((0, 2)), 1.0, 0.0))  # max([]) raised; no reads


def test_projection_extents_equal_numpy():
    """Narrowest and longest widths of projection tables equal numpy's max / min
    reductions (exact), NaN propagating."""
    from perception.stairs_kernels import projection_extents

    rng = np.random.default_rng(8)
    for _ in range(200):
        proj = rng.normal(size=(int(rng.integers(1, 40)), int(rng.integers(1, 40))))
        width = proj.max(axis=0) - proj.min(axis=0)
        assert projection_extents(proj) == (width.min(), width.max())
    proj[0, 0] = np.nan
    assert np.isnan(projection_extents(proj)).all()


def _side_reference(normals, length, outward, window, merge):
    """The plain-Python pass of hull_line the kernel replaced."""
    ox, oy = outward
    cand = [i for i, (nx, ny) in enumerate(normals) if nx * ox + ny * oy >= window]
    if not cand:
        return False, 0.0, 0.0, 0.0
    nc = [normals[i] for i in cand]
    similar = [[a[0] * b[0] + a[1] * b[1] >= merge for b in nc] for a in nc]
    scores = [sum(length[j] for j, s in zip(cand, row, strict=True) if s) for row in similar]
    best = scores.index(max(scores))
    members = [j for j, s in zip(cand, similar[best], strict=True) if s]
    nx = sum(length[j] * normals[j][0] for j in members)
    ny = sum(length[j] * normals[j][1] for j in members)
    return True, nx, ny, sum(length[j] for j in members)


def test_straight_side_equals_the_python_pass():
    """Summed normal and length of the best straight side equal the plain-Python pass
    (exact) on random outlines, boxes (ties between sides) and windows with no edge."""
    import math

    from perception.stairs_edge_kernels import straight_side

    rng = np.random.default_rng(9)
    merge = math.cos(math.radians(8.0))
    empty = 0
    for i, pts in enumerate(_random_point_sets(rng, 150)):
        poly = _hull_reference(pts)
        if i % 5 == 0:
            (x0, y0), (x1, y1) = pts.min(axis=0), pts.max(axis=0)
            poly = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        if len(poly) < 3:
            continue
        E = np.roll(poly, -1, 0) - poly
        length = np.hypot(E[:, 0], E[:, 1])
        N = np.column_stack([E[:, 1] / length, -E[:, 0] / length])
        a = rng.uniform(-np.pi, np.pi)
        outward = (math.cos(a), math.sin(a))
        for deg in (50.0, 35.0, 5.0):
            window = math.cos(math.radians(deg))
            got = straight_side(N, length, outward[0], outward[1], window, merge)
            want = _side_reference(N.tolist(), length.tolist(), outward, window, merge)
            assert got == want
            empty += not want[0]
    assert empty


def _path_reference(z, w, gaps, cand, min_rise, max_rise, min_gap, max_gap):
    n = len(cand)
    best = [(1, w[j]) for j in range(n)]
    prev = [-1] * n
    for j in range(n):
        for i in range(j):
            score = (best[i][0] + 1, best[i][1] + w[j])
            if (
                min_rise <= z[j] - z[i] <= max_rise
                and score > best[j]
                and min_gap <= gaps[cand[i]][cand[j]] <= max_gap
            ):
                best[j], prev[j] = score, i
    j = max(range(n), key=lambda k: best[k])
    chain = []
    while j >= 0:
        chain.append(j)
        j = prev[j]
    return chain[::-1]


def test_chain_path_equals_the_python_programme():
    """The longest chain equals the plain-Python dynamic programme on random levels with
    equal weights (ties) and gaps in and out of range."""
    from perception.stairs_level_kernels import chain_path

    rng = np.random.default_rng(10)
    lengths = []
    for _ in range(300):
        L = int(rng.integers(1, 16))
        z = np.sort(np.round(rng.uniform(0, 1.5, L), 2))
        w = rng.integers(1, 4, L) * 100
        gaps = np.round(rng.uniform(-0.15, 0.35, (L, L)), 2)
        cand = sorted(rng.choice(L, int(rng.integers(1, L + 1)), replace=False).tolist())
        got = chain_path(z[cand], w[cand], gaps, np.array(cand), 0.05, 0.30, -0.08, 0.25)
        want = _path_reference(
            z[cand].tolist(), w[cand].tolist(), gaps.tolist(), cand, 0.05, 0.30, -0.08, 0.25
        )
        assert got.tolist() == want
        lengths.append(len(want))
    assert max(lengths) >= 4


def test_line_offsets_equal_the_python_sums():
    """Nearest and mean offsets from a line equal the plain-Python min / sum (exact)."""
    from perception.stairs_edge_kernels import line_offsets

    rng = np.random.default_rng(11)
    for pts in _random_point_sets(rng, 100):
        poly = _hull_reference(pts)
        a = rng.uniform(-np.pi, np.pi)
        nx, ny, c = float(np.cos(a)), float(np.sin(a)), float(rng.uniform(-2, 2))
        d = [nx * x + ny * y - c for x, y in poly.tolist()]
        assert line_offsets(poly, nx, ny, c) == (min(abs(v) for v in d), sum(d) / len(d))
        assert line_offsets(poly[::-1], nx, ny, c)[0] == min(abs(v) for v in d)


def test_block_minima_equal_numpy_reduceat():
    """Gaps between merged levels equal numpy's two minimum.reduceat passes (exact)."""
    from perception.stairs_level_kernels import block_minima

    rng = np.random.default_rng(12)
    for _ in range(100):
        P = int(rng.integers(2, 20))
        G = rng.normal(size=(P, P))
        perm = rng.permutation(P)
        cuts = np.sort(rng.choice(np.arange(1, P), int(rng.integers(0, P - 1)), replace=False))
        starts = np.concatenate([[0], cuts]).astype(np.intp)
        Gp = G[perm][:, perm]
        want = np.minimum.reduceat(np.minimum.reduceat(Gp, starts, axis=0), starts, axis=1)
        assert block_minima(G, perm.astype(np.intp), starts).tobytes() == want.tobytes()


def test_float_mod_equals_python_modulo():
    """The kernels' fmod-free remainder equals Python's ``%`` bit for bit (signed zeros,
    both ends of its fast range, NaN, infinities, far values)."""
    from perception.stairs_kernels import _float_mod

    two_pi = 2.0 * np.pi
    rng = np.random.default_rng(7)
    xs = np.concatenate(
        [
            rng.uniform(-np.pi, np.pi, 2000),
            rng.uniform(-3 * two_pi, 3 * two_pi, 2000),
            np.arctan2(rng.normal(size=500), rng.normal(size=500)) + np.pi,
            [0.0, -0.0, np.pi, -np.pi, two_pi, -two_pi, 2 * two_pi, np.nextafter(two_pi, 0)],
            [np.nextafter(-two_pi, 0), np.nextafter(2 * two_pi, 0), np.inf, -np.inf, np.nan],
        ]
    ).tolist()
    for x in xs:
        got, want = _float_mod(x, two_pi), x % two_pi
        assert np.float64(got).tobytes() == np.float64(want).tobytes(), (x, got, want)


def test_merged_level_equals_the_numpy_weighted_mean():
    """A level merged from planes averages them in Python floats; its normal, point and
    offset equal numpy's weighted mean to 1e-12 (relative, or 1e-12 absolute near zero)
    and its weight is the inlier sum (2 to 64 random planes, some with no inliers, signed
    zeros, axis-aligned normals)."""
    import math
    from types import SimpleNamespace

    from perception.stairs_outline import Level

    rng = np.random.default_rng(11)

    def reference(planes):
        w = np.array([len(p.inliers) or 1 for p in planes], float)
        n = w @ np.array([p.normal for p in planes])
        normal = (n / math.sqrt(n.dot(n))).tolist()
        point = (w @ np.array([p.centroid for p in planes]) / w.sum()).tolist()
        if normal[2] < 0:
            normal = [-v for v in normal]
        offset = normal[0] * point[0] + normal[1] * point[1] + normal[2] * point[2]
        return normal, point, offset, int(w.sum())

    for trial in range(3000):
        planes = []
        for _ in range(2 + trial % 2 if trial % 3 else int(rng.integers(2, 65))):
            normal = rng.normal(size=3) * [0.05, 0.05, 1.0]
            if trial % 5 == 0:
                normal = np.array([0.0, -0.0, rng.choice([-1.0, 1.0])])
            normal /= np.linalg.norm(normal)
            centroid = rng.normal(size=3) * [2.0, 2.0, 0.5]
            if trial % 7 == 0:
                centroid[rng.integers(3)] = -0.0
            inliers = np.arange(int(rng.choice([0, rng.integers(1, 20000)])))
            planes.append(SimpleNamespace(normal=normal, centroid=centroid, inliers=inliers))
        with np.errstate(invalid="ignore"):  # opposite normals of equal weight: 0 / 0
            lv = Level(planes)
            normal, point, offset, weight = reference(planes)
        np.testing.assert_allclose(lv.normal, normal, rtol=1e-12, atol=1e-12, err_msg=str(trial))
        np.testing.assert_allclose([*lv.cxy, lv.z], point, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(lv.offset, offset, rtol=1e-12, atol=1e-12)
        assert lv.weight == weight, trial
