"""The recursive icosahedron over directions (paper section 3.2, figure 4), and the filing of
glossy records under its faces (``GlossyIndex``: the directional half of the 5D structure).

The regular icosahedron inscribed in the unit sphere has 20 triangular faces;
each face stands for the solid angle it subtends. A face whose record count
passes a threshold is replaced by four faces through the midpoints of its
edges, pushed out to the sphere. Lookups are batched: ``leaf_of(directions)``
finds the leaf face of thousands of directions with a few numpy passes (one per
depth level).

Faces are kept as arrays: ``verts`` (F, 3, 3) unit vectors, ``children`` (F, 4)
(-1 for leaves), ``parent``, ``depth``, ``count`` (records filed under the face).
"""
from __future__ import annotations

import numpy as np

from .spatial import SpatialIndex


def _base_icosahedron():
    t = (1.0 + 5 ** 0.5) / 2.0
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0],
                  [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                  [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], np.float64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
                  [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
                  [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
                  [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    tris = v[f]
    # orient every face counter-clockwise seen from outside
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    flip = np.einsum("ij,ij->i", n, tris.mean(axis=1)) < 0
    tris[flip] = tris[flip][:, [0, 2, 1]]
    return tris


def _edge_normals(tris):
    """Normals of the three great-circle planes through each face's edges, pointing inside the face."""
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    return np.stack([np.cross(a, b), np.cross(b, c), np.cross(c, a)], axis=1)  # (F, 3 edges, 3)


class Icosahedron:
    """A subdividing spherical triangulation; see the module docstring."""

    def __init__(self, split_threshold=64, max_depth=8):
        self.split_threshold = int(split_threshold)
        self.max_depth = int(max_depth)
        self.verts = _base_icosahedron()
        self.children = np.full((20, 4), -1, np.int64)
        self.parent = np.full(20, -1, np.int64)
        self.depth = np.zeros(20, np.int64)
        self.count = np.zeros(20, np.int64)
        self._edges = _edge_normals(self.verts)

    @property
    def face_count(self):
        return len(self.verts)

    @property
    def leaves(self):
        return np.nonzero(self.children[:, 0] < 0)[0]

    def _top_face(self, d):
        # the top-level face containing d: all three edge planes see d on their inner side
        s = np.einsum("fej,nj->nfe", self._edges[:20], d)  # (n, 20, 3)
        inside = (s >= -1e-12).all(axis=2)
        # a direction on an edge belongs to the first face listing it
        face = np.argmax(inside, axis=1)
        none = ~inside.any(axis=1)
        if none.any():  # numerical corner cases: the face whose centre is closest
            centres = self.verts[:20].mean(axis=1)
            face[none] = np.argmax(d[none] @ centres.T, axis=1)
        return face

    def leaf_of(self, directions):
        """Index of the leaf face containing each direction (n, 3), batched."""
        d = np.asarray(directions, np.float64)
        d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
        face = self._top_face(d)
        while True:
            kids = self.children[face]
            inner = kids[:, 0] >= 0
            if not inner.any():
                return face
            idx = np.nonzero(inner)[0]
            ch = kids[idx]  # (k, 4): children 0..2 at the corners, 3 the middle
            # child i (corner i) holds d when d is on the corner side of the middle face's edge opposite it
            mid_edges = self._edges[ch[:, 3]]  # (k, 3, 3): edges of the middle face
            s = np.einsum("kej,kj->ke", mid_edges, d[idx])
            # middle face edges: (m01, m12), (m12, m20), (m20, m01); corner 1 is beyond edge 0,
            # corner 2 beyond edge 1, corner 0 beyond edge 2
            pick = np.full(len(idx), 3)
            pick[s[:, 2] < 0] = 0
            pick[s[:, 0] < 0] = 1
            pick[s[:, 1] < 0] = 2
            face[idx] = ch[np.arange(len(idx)), pick]

    def split(self, f):
        """Replace leaf ``f`` by four faces through its edges' midpoints on the sphere; returns their ids."""
        if self.children[f, 0] >= 0:
            return self.children[f]
        a, b, c = self.verts[f]
        ab, bc, ca = ((x + y) / np.linalg.norm(x + y) for x, y in ((a, b), (b, c), (c, a)))
        new = np.array([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]])
        ids = np.arange(len(self.verts), len(self.verts) + 4)
        self.verts = np.concatenate([self.verts, new])
        self._edges = np.concatenate([self._edges, _edge_normals(new)])
        self.children = np.concatenate([self.children, np.full((4, 4), -1, np.int64)])
        self.parent = np.concatenate([self.parent, np.full(4, f, np.int64)])
        self.depth = np.concatenate([self.depth, np.full(4, self.depth[f] + 1, np.int64)])
        self.count = np.concatenate([self.count, np.zeros(4, np.int64)])
        self.children[f] = ids
        return ids

    def faces_near(self, directions, sin_alpha):
        """Pairs (direction index, leaf face) for every leaf the cone (direction, alpha) may overlap.

        A face is kept when the direction lies within angle alpha outside each of
        its three edge planes (an inflated spherical triangle, a superset of the exact
        overlap). Filing a record under every such leaf lets a lookup search the one
        leaf of its own direction without missing records across an edge.
        """
        d = np.asarray(directions, np.float64)
        d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
        edges = self._edges / np.maximum(np.linalg.norm(self._edges, axis=2, keepdims=True), 1e-300)
        idx = np.repeat(np.arange(len(d)), 20)
        face = np.tile(np.arange(20), len(d))
        while True:
            s = np.einsum("kej,kj->ke", edges[face], d[idx])
            ok = (s >= -sin_alpha).all(axis=1)
            idx, face = idx[ok], face[ok]
            inner = self.children[face, 0] >= 0
            if not inner.any():
                return idx, face
            kids = self.children[face[inner]]
            idx = np.concatenate([idx[~inner], np.repeat(idx[inner], 4)])
            face = np.concatenate([face[~inner], kids.ravel()])

    def solid_angle(self, faces=None):
        """Solid angle of faces (Van Oosterom & Strackee)."""
        v = self.verts if faces is None else self.verts[faces]
        a, b, c = v[:, 0], v[:, 1], v[:, 2]
        num = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = 1 + np.einsum("ij,ij->i", a, b) + np.einsum("ij,ij->i", b, c) + np.einsum("ij,ij->i", c, a)
        return 2 * np.arctan2(np.abs(num), den)


class GlossyIndex:
    """Glossy records filed by direction and position: the 5D structure of section 3.2.

    Each record (sigma, centre, radius) is filed under every leaf face of the icosahedron that its
    S_dir cone may overlap (``Icosahedron.faces_near`` with sin(arccos S_dir)); the pairs
    (record, leaf) are ``pair_rec``, ``pair_face``, and ``index`` holds each pair's validity sphere
    with the leaf as its channel. A lookup for direction omega then searches the one leaf of
    omega (section 4.2.2) without missing records across a face edge. A leaf holding more than
    ``split_threshold`` pairs splits into four (down to ``max_depth``, which keeps leaves at
    least as wide as the cone, unless ``max_depth`` is given) and its records are filed anew under
    the children.
    """

    def __init__(self, s_dir, split_threshold, base_cell, origin, max_depth=None):
        # leaves stay at least as wide as the S_dir cone (edge of a depth-d face ~ 63.4 / 2^d degrees)
        cone = float(np.degrees(np.arccos(np.clip(s_dir, -1, 1))))
        depth = int(np.clip(np.floor(np.log2(63.43 / max(cone, 1e-3))), 0, 8)) if max_depth is None else max_depth
        self.ico = Icosahedron(split_threshold, max_depth=depth)
        self.sin_dir = float(np.sqrt(max(0.0, 1.0 - s_dir ** 2)))
        self.index = SpatialIndex(base_cell, origin)
        self.pair_rec = np.zeros(0, np.int64)
        self.pair_face = np.zeros(0, np.int64)

    def __len__(self):
        return len(self.index)

    def file(self, ids, sigma, centre, radius):
        """File records ``ids`` (directions sigma (k, 3), spheres ``centre`` (k, 3), ``radius`` (k,)).

        ``sigma``, ``centre`` and ``radius`` are the store's full arrays, indexed by record id
        (splitting a leaf files its older records again)."""
        ids = np.asarray(ids, np.int64)
        r_idx, faces = self.ico.faces_near(sigma[ids], self.sin_dir)
        self._add_pairs(ids[r_idx], faces, centre, radius)
        self._split_full_leaves(sigma, centre, radius)

    def forget(self, ids):
        """Unfile records ``ids`` (faces never merge; their counts drop)."""
        if len(self.pair_rec) == 0:
            return
        gone = np.isin(self.pair_rec, ids)
        if gone.any():
            self.index.remove(ids)
            self.pair_rec, self.pair_face = self.pair_rec[~gone], self.pair_face[~gone]
            self.ico.count[:] = np.bincount(self.pair_face, minlength=len(self.ico.count))[:len(self.ico.count)]

    def contains(self, points, directions):
        """Pairs (query index, record id) of the records filed under the leaf of each direction
        whose spheres contain the point."""
        return self.index.contains(points, self.ico.leaf_of(directions))

    def _add_pairs(self, r_ids, faces, centre, radius):
        self.pair_rec = np.concatenate([self.pair_rec, r_ids])
        self.pair_face = np.concatenate([self.pair_face, faces])
        np.add.at(self.ico.count, faces, 1)
        self.index.insert(r_ids, centre[r_ids], radius[r_ids], faces)

    def _split_full_leaves(self, sigma, centre, radius):
        """Split every full leaf, all of one round at once (one pass over the index per round)."""
        ico = self.ico
        while True:
            full = np.nonzero((ico.count > ico.split_threshold) & (ico.children[:, 0] < 0)
                              & (ico.depth < ico.max_depth))[0]
            if len(full) == 0:
                return
            moving = np.isin(self.pair_face, full)
            members, old_face = self.pair_rec[moving], self.pair_face[moving]
            self.index.remove_pairs(members, old_face)
            self.pair_rec, self.pair_face = self.pair_rec[~moving], self.pair_face[~moving]
            ico.count[full] = 0
            kids = np.concatenate([ico.split(f) for f in full])
            uniq = np.unique(members)
            r_idx, near = ico.faces_near(sigma[uniq], self.sin_dir)
            # file each moved record under the children of the faces it was in
            parent_ok = np.isin(near, kids)
            r_ids, near = uniq[r_idx[parent_ok]], near[parent_ok]
            was_in = set(zip(members.tolist(), old_face.tolist()))
            keep = np.fromiter(((int(r), int(ico.parent[f])) in was_in for r, f in zip(r_ids, near)), bool,
                               count=len(r_ids))
            self._add_pairs(r_ids[keep], near[keep], centre, radius)
