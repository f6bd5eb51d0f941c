"""Meshes with texture coordinates for the user-scene builders (numpy, no bpy).

A shape is a ``Shape(verts, faces, uv)``: verts (n, 3) floats, faces a list of vertex-index
sequences (any sizes) or an (m, k) array, wound so their normals point outward, and uv (corners, 2) the texture
coordinates of every face corner in the order of ``faces`` (a UV map's loop order in Blender).
``common.mesh_object(name, *shape, material)`` or ``common.shape_object`` turns one into an object.
"""
from typing import NamedTuple

import numpy as np


class Shape(NamedTuple):
    verts: np.ndarray
    faces: list
    uv: np.ndarray


def merge(*shapes):
    """One shape of several (vertex indices offset)."""
    verts, faces, uvs, base = [], [], [], 0
    for s in shapes:
        verts.append(np.asarray(s.verts, dtype=np.float64))
        faces.extend([[base + int(i) for i in f] for f in s.faces])
        uvs.append(np.asarray(s.uv, dtype=np.float64))
        base += len(s.verts)
    return Shape(np.concatenate(verts), faces, np.concatenate(uvs))


def compact(shape):
    """The shape without the vertices no face uses (indices renumbered)."""
    used = np.unique(np.concatenate([np.asarray(f) for f in shape.faces]))
    new_index = np.full(len(shape.verts), -1, dtype=np.int64)
    new_index[used] = np.arange(len(used))
    return Shape(np.asarray(shape.verts)[used], [new_index[np.asarray(f)].tolist() for f in shape.faces],
                 shape.uv)


def transformed(shape, matrix=None, offset=(0.0, 0.0, 0.0)):
    """The shape with its vertices mapped by ``matrix`` (3 x 3, applied as M @ p) and then moved."""
    m = np.eye(3) if matrix is None else np.asarray(matrix, dtype=np.float64)
    return Shape(np.asarray(shape.verts) @ m.T + np.asarray(offset), shape.faces, shape.uv)


def grid(points, wrap_u=False, uv_scale=(1.0, 1.0)):
    """Quads over a (rows, cols, 3) grid of points: row i runs along u, rows go along v.

    The quad (i, j) has corners (i, j), (i, j+1), (i+1, j+1), (i+1, j): its normal is
    d/du x d/dv. wrap_u joins the last column to the first (a closed ring, u reaching 1 there).
    The corner texture coordinates are (j / quads along u, i / (rows - 1)) times uv_scale."""
    points = np.asarray(points, dtype=np.float64)
    rows, cols = points.shape[:2]
    quads_u = cols if wrap_u else cols - 1
    i, j = np.meshgrid(np.arange(rows - 1), np.arange(quads_u), indexing="ij")
    i, j = i.ravel(), j.ravel()
    corner_i = np.stack([i, i, i + 1, i + 1], axis=1)
    corner_j = np.stack([j, j + 1, j + 1, j], axis=1)
    faces = corner_i * cols + corner_j % cols
    uv = np.stack([corner_j / quads_u * uv_scale[0], corner_i / (rows - 1) * uv_scale[1]], axis=-1)
    return Shape(points.reshape(-1, 3), faces.tolist(), uv.reshape(-1, 2))


def revolve(profile, segments=48, uv_scale=(1.0, 1.0)):
    """A surface of revolution about +Z: ``profile`` (k, 2) of (radius, z) points, the outside on the
    right of the profile's direction (bottom to top for a wall, outward for a base). An end of the
    profile at radius 0 closes on the axis with a fan of triangles (one pole vertex)."""
    profile = np.asarray(profile, dtype=np.float64)
    phi = 2.0 * np.pi * np.arange(segments) / segments
    pts = np.stack([profile[:, :1] * np.cos(phi), profile[:, :1] * np.sin(phi),
                    np.broadcast_to(profile[:, 1:2], (len(profile), segments))], axis=-1)
    shape = grid(pts, wrap_u=True, uv_scale=uv_scale)
    poles = [r for r in (0, len(profile) - 1) if profile[r, 0] == 0.0]
    if not poles:
        return shape
    # collapse each pole row onto its first vertex and drop the duplicated corner of its quads
    verts_of = np.arange(len(shape.verts))
    for r in poles:
        verts_of[r * segments:(r + 1) * segments] = r * segments
    faces, uvs = [], []
    for face, uv in zip(shape.faces, shape.uv.reshape(-1, 4, 2)):
        face = [int(verts_of[k]) for k in face]
        keep = [c for c in range(4) if face[c] != face[c - 1]]
        faces.append([face[c] for c in keep])
        uvs.append(uv[keep])
    return compact(Shape(shape.verts, faces, np.concatenate(uvs)))


def torus(major=1.0, minor=0.25, segments=48, sides=24, uv_scale=(1.0, 1.0)):
    """A torus about +Z: u around the main ring, v around the tube (from the outside equator)."""
    phi = 2.0 * np.pi * np.arange(segments) / segments
    theta = 2.0 * np.pi * np.arange(sides + 1) / sides
    ring = major + minor * np.cos(theta)[:, None]
    pts = np.stack([ring * np.cos(phi), ring * np.sin(phi),
                    np.broadcast_to(minor * np.sin(theta)[:, None], (sides + 1, segments))], axis=-1)
    shape = grid(pts, wrap_u=True, uv_scale=uv_scale)
    # the last tube row duplicates the first one: weld it (the uv keeps v = 1 there)
    weld = np.arange(len(shape.verts))
    weld[sides * segments:] -= sides * segments
    return compact(Shape(shape.verts, [[int(weld[k]) for k in f] for f in shape.faces], shape.uv))


def box(lo, hi, metres_per_tile=1.0):
    """An axis-aligned box, 6 outward quads; each face's uv is a planar projection on its two axes
    in units of ``metres_per_tile`` (so a texture keeps its real size across boxes)."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    corners = np.array([[lo[0], lo[1], lo[2]], [hi[0], lo[1], lo[2]], [hi[0], hi[1], lo[2]],
                        [lo[0], hi[1], lo[2]], [lo[0], lo[1], hi[2]], [hi[0], lo[1], hi[2]],
                        [hi[0], hi[1], hi[2]], [lo[0], hi[1], hi[2]]])
    quads = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (2, 3, 7, 6), (1, 2, 6, 5), (3, 0, 4, 7)]
    axes = [(0, 1), (0, 1), (0, 2), (0, 2), (1, 2), (1, 2)]  # the face's two in-plane axes
    verts = corners[np.array(quads).ravel()]
    uv = np.concatenate([corners[list(q)][:, list(a)] for q, a in zip(quads, axes)]) / metres_per_tile
    return Shape(verts, [[4 * f + c for c in range(4)] for f in range(6)], uv)


def quad(corners, uv=((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0))):
    """One quad of four corners (its normal by the right-hand rule) with the given corner uvs."""
    return Shape(np.asarray(corners, dtype=np.float64), [[0, 1, 2, 3]], np.asarray(uv, dtype=np.float64))


def panel(corners, facing, axis_u, axis_v, metres_per_tile=1.0):
    """A planar quad of four corners wound so its normal points toward the point ``facing``, with
    texture coordinates = the corners' coordinates along axis_u and axis_v (unit vectors) in units of
    ``metres_per_tile`` (walls and floors: a texture keeps its real size over every panel)."""
    q = np.asarray(corners, dtype=np.float64)
    normal = np.cross(q[1] - q[0], q[2] - q[0])
    if np.dot(normal, np.asarray(facing, dtype=np.float64) - q.mean(axis=0)) < 0:
        q = q[::-1]
    uv = np.stack([q @ np.asarray(axis_u, dtype=np.float64), q @ np.asarray(axis_v, dtype=np.float64)], axis=1)
    return quad(q, uv / metres_per_tile)
