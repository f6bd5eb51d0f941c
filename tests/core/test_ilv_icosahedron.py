"""The recursive icosahedron over directions (paper section 3.2, figure 4) and the filing of glossy
records under its leaves (``GlossyIndex``, the product's path) against brute force.

Containment is tested with the face's own great-circle planes, computed here from the
vertices (not with the class's cached edge normals), oriented towards the face's third
vertex so that the test does not depend on the winding the class chose.
"""
import numpy as np
import pytest

from ilv_engine.ilv.icosahedron import GlossyIndex, Icosahedron


def random_directions(rng, n):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def edge_planes(tris):
    """(F, 3, 3) unit normals of the great-circle planes through the edges of faces tris (F, 3, 3).

    Each points to the side of the vertex opposite its edge, i.e. into the face.
    """
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    planes = []
    for p, q, opp in ((a, b, c), (b, c, a), (c, a, b)):
        nrm = np.cross(p, q)
        nrm *= np.sign(np.einsum("ij,ij->i", nrm, opp))[:, None]
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        planes.append(nrm)
    return np.stack(planes, axis=1)


def edge_tests(tris, d):
    """(n, F, 3) signed distances of directions d (n, 3) to the edge planes of every face in tris."""
    return np.einsum("fej,nj->nfe", edge_planes(tris), d)


def spherical_area(tris):
    """Solid angle of spherical triangles by Girard's theorem (angle excess), independent of the class."""
    def angle(p, q, r):  # angle at p between the great circles to q and r
        tq = q - np.einsum("ij,ij->i", q, p)[:, None] * p
        tr = r - np.einsum("ij,ij->i", r, p)[:, None] * p
        cos = np.einsum("ij,ij->i", tq, tr) / (np.linalg.norm(tq, axis=1) * np.linalg.norm(tr, axis=1))
        return np.arccos(np.clip(cos, -1, 1))
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    return angle(a, b, c) + angle(b, c, a) + angle(c, a, b) - np.pi


def test_base_icosahedron():
    ico = Icosahedron()
    assert ico.face_count == 20
    assert len(ico.leaves) == 20
    v = ico.verts.reshape(-1, 3)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-12)
    distinct = np.unique(np.round(v, 9), axis=0)
    assert len(distinct) == 12
    # every vertex is shared by exactly 5 faces, and every edge by 2 faces
    for p in distinct:
        assert np.sum(np.all(np.abs(v - p) < 1e-9, axis=1)) == 5
    # a regular icosahedron: all 30 edges of the same length, 4 / sqrt(10 + 2 sqrt 5) for unit circumradius
    edge = 4.0 / np.sqrt(10 + 2 * np.sqrt(5))
    for i, j in ((0, 1), (1, 2), (2, 0)):
        np.testing.assert_allclose(np.linalg.norm(ico.verts[:, i] - ico.verts[:, j], axis=1), edge, rtol=1e-12)
    omega = ico.solid_angle()
    np.testing.assert_allclose(omega.sum(), 4 * np.pi, rtol=1e-12)
    np.testing.assert_allclose(omega, 4 * np.pi / 20, rtol=1e-12)
    np.testing.assert_allclose(omega, spherical_area(ico.verts), rtol=1e-10)


def test_base_faces_tile_the_sphere():
    """Every random direction is inside exactly one top-level face."""
    ico = Icosahedron()
    d = random_directions(np.random.default_rng(11), 4000)
    inside = (edge_tests(ico.verts, d) >= -1e-9).all(axis=2)
    np.testing.assert_array_equal(inside.sum(axis=1), 1)
    np.testing.assert_array_equal(ico.leaf_of(d), np.argmax(inside, axis=1))


@pytest.mark.parametrize("face", [0, 7, 19])
def test_split_children(face):
    ico = Icosahedron()
    parent = ico.verts[face].copy()
    kids = ico.split(face)
    assert len(kids) == 4 and len(set(kids.tolist())) == 4
    assert ico.face_count == 24
    np.testing.assert_array_equal(ico.children[face], kids)
    np.testing.assert_array_equal(ico.parent[kids], face)
    np.testing.assert_array_equal(ico.depth[kids], 1)
    assert face not in ico.leaves and set(kids.tolist()) <= set(ico.leaves.tolist())
    cv = ico.verts[kids]
    np.testing.assert_allclose(np.linalg.norm(cv.reshape(-1, 3), axis=1), 1.0, atol=1e-12)
    # the children's corners are the parent's corners and the edge midpoints pushed to the sphere
    corners = {tuple(np.round(p, 9)) for p in cv.reshape(-1, 3)}
    a, b, c = parent
    expected = [a, b, c] + [(x + y) / np.linalg.norm(x + y) for x, y in ((a, b), (b, c), (c, a))]
    assert corners == {tuple(np.round(p, 9)) for p in expected}
    np.testing.assert_allclose(ico.solid_angle(kids).sum(), ico.solid_angle([face])[0], rtol=1e-12)
    np.testing.assert_allclose(ico.solid_angle(kids), spherical_area(cv), rtol=1e-9)
    # splitting a face twice changes nothing
    np.testing.assert_array_equal(ico.split(face), kids)
    assert ico.face_count == 24


def check_assignment(ico, d, face):
    """Brute force: each direction in its leaf, in exactly one leaf; counts; thresholds; centroids."""
    leaves = ico.leaves
    assert (ico.children[face, 0] < 0).all(), "records must sit on leaves"
    own = np.einsum("nej,nj->ne", edge_planes(ico.verts[face]), d)  # each direction against its own face
    assert (own >= -1e-9).all(), f"{np.sum((own < -1e-9).any(axis=1))} directions outside their leaf"
    inside = (edge_tests(ico.verts[leaves], d) >= -1e-9).all(axis=2)  # (n, leaves)
    np.testing.assert_array_equal(inside.sum(axis=1), 1)
    np.testing.assert_array_equal(leaves[np.argmax(inside, axis=1)], face)
    np.testing.assert_array_equal(ico.leaf_of(d), face)
    counts = np.bincount(face, minlength=ico.face_count)
    np.testing.assert_array_equal(ico.count[leaves], counts[leaves])
    over = leaves[ico.count[leaves] > ico.split_threshold]
    assert (ico.depth[over] == ico.max_depth).all()
    # the leaves tile the sphere
    np.testing.assert_allclose(ico.solid_angle(leaves).sum(), 4 * np.pi, rtol=1e-9)
    centroid = ico.verts[leaves].mean(axis=1)
    np.testing.assert_array_equal(ico.leaf_of(centroid), leaves)


def file_all(glossy, d, ids):
    """File records ``ids`` of directions ``d`` (every record's, by id) as the store does; returns
    each record's leaf (-1: not filed). With S_dir = 1 (no cone) a record sits in one leaf only."""
    glossy.file(ids, d, np.zeros((len(d), 3)), np.full(len(d), 0.1))
    face = np.full(len(d), -1)
    assert len(np.unique(glossy.pair_rec)) == len(glossy.pair_rec), "a record in two leaves"
    face[glossy.pair_rec] = glossy.pair_face
    return face


def point_filing(split_threshold, max_depth):
    """The glossy records' filing with S_dir = 1: each record in the leaf of its direction."""
    return GlossyIndex(1.0, split_threshold, 1.0 / 4096, np.zeros(3), max_depth=max_depth)


def test_filing_one_batch():
    rng = np.random.default_rng(5)
    glossy = point_filing(split_threshold=4, max_depth=3)
    ico = glossy.ico
    d = random_directions(rng, 3000)
    face = file_all(glossy, d, np.arange(len(d)))
    assert (ico.children[:, 0] >= 0).sum() > 20  # faces that split
    assert ico.depth.max() == 3
    # with 3000 directions over at most 1280 depth-3 leaves some leaves must stay above the threshold
    leaves = ico.leaves
    assert (ico.count[leaves] > ico.split_threshold).any()
    check_assignment(ico, d, face)


def test_filing_incremental_batches():
    """Records filed in batches, as the cache does: old records keep their face unless it splits."""
    rng = np.random.default_rng(6)
    glossy = point_filing(split_threshold=3, max_depth=5)
    ico = glossy.ico
    d = np.zeros((0, 3))
    face = np.zeros(0, np.int64)
    for size in (1, 7, 50, 400, 1500):
        new = random_directions(rng, size)
        # clustered directions too, so that some faces split deep
        new[: size // 3] = random_directions(rng, size // 3) * 0.05 + np.array([0.3, -0.5, 0.81])
        new /= np.linalg.norm(new, axis=1, keepdims=True)
        d = np.concatenate([d, new])
        old_face = face
        face = file_all(glossy, d, np.arange(len(d) - size, len(d)))
        moved = face[:len(old_face)] != old_face
        # only records of faces that split move, and they move to descendants
        assert (ico.children[old_face[moved], 0] >= 0).all()
        up = face[:len(old_face)][moved]
        while (ico.depth[up] > ico.depth[old_face[moved]]).any():
            up = np.where(ico.depth[up] > ico.depth[old_face[moved]], ico.parent[up], up)
        np.testing.assert_array_equal(up, old_face[moved])
        check_assignment(ico, d, face)
    assert ico.depth.max() == 5


def test_forget_counts():
    rng = np.random.default_rng(8)
    glossy = point_filing(split_threshold=10, max_depth=4)
    ico = glossy.ico
    d = random_directions(rng, 500)
    face = file_all(glossy, d, np.arange(len(d)))
    gone = np.arange(0, 500, 3)
    glossy.forget(gone)
    keep = np.setdiff1d(np.arange(500), gone)
    np.testing.assert_array_equal(ico.count[ico.leaves], np.bincount(face[keep], minlength=ico.face_count)[ico.leaves])
    assert set(glossy.pair_rec.tolist()) == set(keep.tolist())


def test_a_record_is_filed_under_every_leaf_its_cone_reaches():
    """Section 4.2.2 searches only the leaf of omega: every omega within S_dir of a record's sigma
    must find the record there, across face edges and through splits."""
    rng = np.random.default_rng(9)
    s_dir = 0.995  # a 5.7 degree cone: leaves down to depth 3
    glossy = GlossyIndex(s_dir, 8, 1.0 / 4096, np.zeros(3))
    sigma = random_directions(rng, 1500)
    sigma[:500] = random_directions(rng, 500) * 0.1 + np.array([0.0, 0.6, 0.8])  # a cluster: deep splits
    sigma /= np.linalg.norm(sigma, axis=1, keepdims=True)
    for a in range(0, 1500, 250):
        glossy.file(np.arange(a, a + 250), sigma, np.zeros((1500, 3)), np.full(1500, 0.1))
    assert glossy.ico.depth.max() == glossy.ico.max_depth == 3
    # directions at random angles inside each record's cone (up to its rim)
    rec = np.repeat(np.arange(1500), 20)
    t = np.cross(sigma[rec], random_directions(rng, len(rec)))
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    angle = np.arccos(s_dir) * np.sqrt(rng.random(len(rec))) * 0.999
    omega = np.cos(angle)[:, None] * sigma[rec] + np.sin(angle)[:, None] * t
    filed = set(zip(glossy.pair_rec.tolist(), glossy.pair_face.tolist()))
    leaf = glossy.ico.leaf_of(omega)
    missing = [(r, f) for r, f in zip(rec.tolist(), leaf.tolist()) if (r, f) not in filed]
    assert not missing, f"{len(missing)} of {len(rec)} directions miss their record"
    np.testing.assert_array_equal(glossy.ico.count, np.bincount(glossy.pair_face, minlength=glossy.ico.face_count))

