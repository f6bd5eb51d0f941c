"""The recursive icosahedron over directions (paper section 3.2, figure 4).

The regular icosahedron inscribed in the unit sphere has 20 triangular faces;
each face stands for the solid angle it subtends. A face whose record count
passes a threshold is replaced by four faces through the midpoints of its
edges, pushed out to the sphere. Lookups are batched: ``leaf_of(directions)``
finds the leaf face of thousands of directions with a few numpy passes (one per
depth level).

Faces are kept as arrays: ``verts`` (F, 3, 3) unit vectors, ``children`` (F, 4)
(-1 for leaves), ``parent``, ``depth``, ``count`` (records stored in the face).
"""
from __future__ import annotations

import numpy as np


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

    def assign(self, sigma, face):
        """Give records without a face (``face == -1``) their leaf and split the faces past the threshold.

        ``sigma`` (n, 3) are the records' directions and ``face`` their current
        leaves. Records of a split face move to its children. Returns the new
        ``face`` array and the faces that were split.
        """
        face = np.array(face, np.int64, copy=True)
        new = face < 0
        if new.any():
            face[new] = self.leaf_of(sigma[new])
            np.add.at(self.count, face[new], 1)
        split = []
        while True:
            over = np.nonzero((self.count > self.split_threshold) & (self.children[:, 0] < 0)
                              & (self.depth < self.max_depth))[0]
            if len(over) == 0:
                return face, split
            for f in over:
                self.split(f)
                members = np.nonzero(face == f)[0]
                face[members] = self.leaf_of(sigma[members])
                np.add.at(self.count, face[members], 1)
                split.append(int(f))

    def remove(self, face):
        """Forget records stored at leaves ``face`` (counts only; faces never merge)."""
        np.subtract.at(self.count, np.asarray(face, np.int64), 1)

    def solid_angle(self, faces=None):
        """Solid angle of faces (Van Oosterom & Strackee)."""
        v = self.verts if faces is None else self.verts[faces]
        a, b, c = v[:, 0], v[:, 1], v[:, 2]
        num = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = 1 + np.einsum("ij,ij->i", a, b) + np.einsum("ij,ij->i", b, c) + np.einsum("ij,ij->i", c, a)
        return 2 * np.arctan2(np.abs(num), den)
