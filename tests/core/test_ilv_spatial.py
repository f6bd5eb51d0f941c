"""The multi-level hashed grid of validity spheres against brute-force containment, and its compiled
search (``Snapshot.contains``) against the numpy oracle (``oracles/ilv.py``)."""
import numpy as np
import pytest

from ilv_engine.ilv.spatial import SpatialIndex
from oracles import ilv as oracle
from test_ilv_render import rendered_cache

H0 = 1.0 / 4096  # the cache's base cell for a scene of unit diagonal


def random_records(rng, n, scales):
    """Centres in a unit-ish box and radii drawn from several scales (log-uniform around each)."""
    centres = rng.uniform(-0.5, 1.5, size=(n, 3))
    scale = rng.choice(np.asarray(scales, np.float64), size=n)
    radii = scale * np.exp(rng.uniform(-1.0, 1.0, size=n))
    return centres, radii


def query_points(rng, centres, radii, n_inside, n_free):
    """Points inside random spheres (down to their surface), near their surface, and anywhere."""
    k = rng.integers(0, len(centres), n_inside)
    d = rng.normal(size=(n_inside, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    frac = np.concatenate([rng.uniform(0, 1, n_inside - n_inside // 4), rng.uniform(0.98, 1.0, n_inside // 4)])
    inside = centres[k] + d * (radii[k] * frac)[:, None]
    free = rng.uniform(-0.6, 1.6, size=(n_free, 3))
    return np.concatenate([inside, free])


def brute_pairs(points, centres, radii):
    d2 = ((points[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2)
    q, r = np.nonzero(d2 < radii[None, :] ** 2)
    return set(zip(q.tolist(), r.tolist()))


def pairs(index, points):
    """The grid's candidate pairs (every record entered under the points' cells) as a set."""
    q, r = oracle.candidates(index.snapshot(), points)
    assert q.dtype.kind == "i" and r.dtype.kind == "i" and len(q) == len(r)
    got = list(zip(q.tolist(), r.tolist()))
    assert len(got) == len(set(got)), "duplicate (query, record) pairs"
    return set(got)


SCALES = {
    "near_zero": [1e-9, 1e-6],
    "cells": [H0 / 3, H0, 5 * H0],
    "mixed": [1e-7, 1e-3, 0.02, 0.1],
    "large": [0.1, 0.3, 0.6],       # diameters up to 3.3: the top levels (h0 2^14 = 4)
}
SEEDS = {"near_zero": 1, "cells": 2, "mixed": 3, "large": 4}


@pytest.mark.parametrize("name", list(SCALES))
def test_candidates_superset_of_brute_force(name):
    rng = np.random.default_rng(SEEDS[name])
    centres, radii = random_records(rng, 400, SCALES[name])
    idx = SpatialIndex(H0, origin=(-0.51, -0.52, -0.53))
    idx.insert(np.arange(len(centres)), centres, radii)
    pts = query_points(rng, centres, radii, 1500, 500)
    want = brute_pairs(pts, centres, radii)
    got = pairs(idx, pts)
    assert len(want) > 1000
    missing = want - got
    assert not missing, f"{len(missing)} of {len(want)} containing records not returned, e.g. {sorted(missing)[:3]}"


def test_ids_are_the_given_ids():
    rng = np.random.default_rng(3)
    centres, radii = random_records(rng, 50, [0.05])
    ids = rng.permutation(10_000)[:50] + 123
    idx = SpatialIndex(H0)
    idx.insert(ids, centres, radii)
    got = pairs(idx, centres)  # each centre is inside its own sphere
    for i, rid in enumerate(ids):
        assert (i, int(rid)) in got
    assert {r for _, r in got} <= set(ids.tolist())


def test_radius_beyond_top_level_still_found():
    """A sphere wider than the top level's cell (h0 2^max_level) must still be found everywhere inside it.

    ``_level`` clips the level at ``max_level``; the sphere then overlaps more cells per axis than the
    fixed few (per axis) it is entered into. Latent with the cache's own settings (base cell diagonal / 4096,
    radii <= 0.25 diagonal), but any SpatialIndex user with big spheres or a small max_level loses records.
    """
    idx = SpatialIndex(0.01, origin=(0, 0, 0), max_level=3)  # top cell 0.08
    centres = np.array([[0.5, 0.5, 0.5]])
    radii = np.array([0.3])
    idx.insert([0], centres, radii)
    rng = np.random.default_rng(4)
    pts = query_points(rng, centres, radii, 400, 0)
    want = brute_pairs(pts, centres, radii)
    got = pairs(idx, pts)
    missing = want - got
    assert not missing, f"{len(missing)} of {len(want)} points inside the sphere get no candidate"


def test_incremental_inserts_equal_one_batch():
    rng = np.random.default_rng(9)
    centres, radii = random_records(rng, 3000, [1e-6, 2 * H0, 0.01, 0.05])
    pts = query_points(rng, centres, radii, 2000, 300)
    one = SpatialIndex(H0)
    one.insert(np.arange(len(centres)), centres, radii)
    inc = SpatialIndex(H0)
    start = 0
    sizes = rng.integers(1, 60, 200)
    for size in sizes:
        stop = min(start + int(size), len(centres))
        if stop > start:
            inc.insert(np.arange(start, stop), centres[start:stop], radii[start:stop])
        start = stop
    inc.insert(np.arange(start, len(centres)), centres[start:], radii[start:])
    # len() counts grid entries: several times the side table's merge threshold (4096 entries)
    assert len(inc) == len(one) > 3 * 4096
    a, b = pairs(inc, pts), pairs(one, pts)
    assert a == b
    assert brute_pairs(pts, centres, radii) <= a
    # empty batches are fine
    inc.insert(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0))
    assert pairs(inc, pts) == b


def test_remove_drops_records():
    rng = np.random.default_rng(10)
    centres, radii = random_records(rng, 2000, [2 * H0, 0.02, 0.1])
    pts = query_points(rng, centres, radii, 1500, 200)
    idx = SpatialIndex(H0)
    # a large batch (merged into the main table) then small ones (left in the side table)
    idx.insert(np.arange(1500), centres[:1500], radii[:1500])
    for a in range(1500, 2000, 100):
        idx.insert(np.arange(a, a + 100), centres[a:a + 100], radii[a:a + 100])
    gone = rng.choice(2000, 700, replace=False)
    idx.remove(gone)
    keep = np.setdiff1d(np.arange(2000), gone)
    ref = SpatialIndex(H0)
    ref.insert(keep, centres[keep], radii[keep])
    got = pairs(idx, pts)
    assert not ({r for _, r in got} & set(gone.tolist()))
    assert got == pairs(ref, pts)
    want = {(q, r) for q, r in brute_pairs(pts, centres, radii) if r not in set(gone.tolist())}
    assert want <= got
    idx.remove(keep)
    assert pairs(idx, pts) == set()
    assert len(idx) == 0


def test_points_outside_everything():
    rng = np.random.default_rng(12)
    centres, radii = random_records(rng, 500, [1e-6, 0.01, 0.3])
    # base cell 0.01: grid indices wrap (if at all) only beyond 80 units, so the far points below
    # cannot alias onto the records' cells
    idx = SpatialIndex(0.01)
    assert pairs(idx, centres) == set()  # empty index
    idx.insert(np.arange(500), centres, radii)
    assert brute_pairs(centres, centres, radii) <= pairs(idx, centres)
    # every sphere lies in [-1.4, 2.4]^3 and its cells (at most 2 r or 4 r wide) within [-5, 6]^3
    far = np.concatenate([rng.uniform(12, 30, size=(200, 3)), -rng.uniform(12, 30, size=(200, 3)),
                          np.array([[25.0, -20.0, 15.0]])])
    q, r = oracle.candidates(idx.snapshot(), far)
    assert len(q) == 0 and len(r) == 0
    idx.clear()
    assert len(idx) == 0 and pairs(idx, centres) == set()


def test_record_search_matches_the_oracle(rng):
    """The ILV cache's spatial index (irradiance records, and by icosahedron face as the glossy
    records' channel): the compiled search gives the oracle's pairs in the oracle's order."""
    cache = rendered_cache()
    assert len(cache.records) > 20
    pts = cache.records.position[rng.integers(0, len(cache.records), 3000)] + rng.normal(0, 0.05, (3000, 3))
    snap = cache.spatial.snapshot()
    qa, ra = oracle.contains(snap, pts)
    qb, rb = snap.contains(pts)
    assert len(qa) > 3000
    np.testing.assert_array_equal(qa, qb)
    np.testing.assert_array_equal(ra, rb)
    faces = rng.integers(0, 80, 3000)
    qa, ra = oracle.contains(snap, pts, faces)
    qb, rb = cache.spatial.contains(pts, faces)
    np.testing.assert_array_equal(qa, qb)
    np.testing.assert_array_equal(ra, rb)
    # the same for a whole index of random spheres at every scale, and the far points of none
    centres, radii = random_records(rng, 2000, [2 * H0, 0.01, 0.1, 0.4])
    idx = SpatialIndex(H0)
    for a in range(0, 2000, 300):  # a merged main table and a side table
        idx.insert(np.arange(a, min(a + 300, 2000)), centres[a:a + 300], radii[a:a + 300])
    pts = np.concatenate([query_points(rng, centres, radii, 3000, 500), rng.uniform(12, 30, (50, 3))])
    (qa, ra), (qb, rb) = oracle.contains(idx.snapshot(), pts), idx.contains(pts)
    assert len(qa) > 3000
    np.testing.assert_array_equal(qa, qb)
    np.testing.assert_array_equal(ra, rb)
