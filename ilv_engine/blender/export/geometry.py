"""Evaluated geometry -> the world-space triangle arrays of :class:`~ilv_engine.scene.SceneModel`.

Each distinct evaluated geometry (see :func:`geometry_key`) is turned into local arrays once
(``to_mesh`` / ``to_mesh_clear``, ``foreach_get`` only) and the instances sharing it are
transformed together with numpy (:func:`transform_instances`). Corner normals come from
``Mesh.corner_normals`` (Blender 4.1+). Non-finite and zero-area triangles are dropped by
:func:`~ilv_engine.scene.clean_geometry`, with a message that counts them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...scene import clean_geometry

GEOMETRY_TYPES = frozenset({"MESH", "CURVE", "SURFACE", "META", "FONT"})


@dataclass
class LocalMesh:
    """One evaluated geometry in object space."""

    co: np.ndarray            # (V, 3) float32 vertex positions
    corner_normals: np.ndarray  # (L, 3) float32
    tri_verts: np.ndarray     # (T, 3) int32 into co
    tri_loops: np.ndarray     # (T, 3) int32 into corner_normals
    slot: np.ndarray          # (T,) int32 material slot


# --------------------------------------------------------------------------- reading one mesh

def _foreach(collection, attr, count, dtype):
    out = np.empty(count, dtype)
    if count:
        collection.foreach_get(attr, out)
    return out


def _face_material_index(mesh, tri_count):
    """Material slot per loop triangle (via the face index: much faster than per-triangle RNA)."""
    attr = mesh.attributes.get("material_index")
    if attr is None or attr.domain != "FACE":
        return np.zeros(tri_count, np.int32)
    tri_face = _foreach(mesh.loop_triangle_polygons, "value", tri_count, np.int32)
    face_mat = _foreach(attr.data, "value", len(mesh.polygons), np.int32)
    return face_mat[tri_face]


def read_mesh(mesh):
    """Local arrays of a bpy Mesh (None when it has no triangles)."""
    tri_count = len(mesh.loop_triangles)
    if tri_count == 0:
        return None
    position = mesh.attributes.get("position")
    source = (position.data, "vector") if position is not None else (mesh.vertices, "co")
    co = _foreach(*source, 3 * len(mesh.vertices), np.float32).reshape(-1, 3)
    normals = _foreach(mesh.corner_normals, "vector", 3 * len(mesh.loops), np.float32).reshape(-1, 3)
    tri_loops = _foreach(mesh.loop_triangles, "loops", 3 * tri_count, np.int32).reshape(-1, 3)
    return LocalMesh(co, normals, _triangle_vertices(mesh, tri_loops), tri_loops,
                     _face_material_index(mesh, tri_count))


def _triangle_vertices(mesh, tri_loops):
    """Vertex indices (T, 3) of the loop triangles.

    The corner -> vertex map is read from the ``.corner_vert`` attribute when Blender exposes
    it (a contiguous int array: ~100x faster than ``loop_triangles.foreach_get("vertices")``
    on 1M triangles); otherwise from the loop triangles themselves.
    """
    attr = mesh.attributes.get(".corner_vert")
    if attr is not None and attr.domain == "CORNER" and attr.data_type == "INT":
        corner_vert = _foreach(attr.data, "value", len(mesh.loops), np.int32)
        return corner_vert[tri_loops]
    return _foreach(mesh.loop_triangles, "vertices", tri_loops.size, np.int32).reshape(-1, 3)


def evaluate_object_mesh(obj):
    """Local arrays of an evaluated object's final geometry; ``to_mesh`` is always cleared."""
    try:
        mesh = obj.to_mesh()
        return None if mesh is None else read_mesh(mesh)
    finally:
        obj.to_mesh_clear()


def geometry_key(obj):
    """Identity of an evaluated object's final geometry.

    An evaluated mesh object's ``data`` is its evaluated mesh (modifiers applied), shared by
    linked duplicates without modifiers and by every instance of it. Other types keep their
    curve/metaball data there, so their key also names the (original) object.
    """
    data = obj.data.as_pointer() if obj.data is not None else 0
    if obj.type == "MESH":
        return ("MESH", data)
    return (obj.type, obj.original.as_pointer(), data)


# --------------------------------------------------------------------------- instances

def normal_matrices(r):
    """Normal matrices of a (k, 3, 3) stack: the inverse transposes up to a positive factor
    (cofactor matrix x sign(det)), defined for singular matrices too; and the determinants."""
    a, b, c = r[:, :, 0], r[:, :, 1], r[:, :, 2]
    cof = np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)], axis=2)
    det = np.einsum("ki,ki->k", a, cof[:, :, 0])
    return cof * np.where(det < 0, -1.0, 1.0)[:, None, None], det


def transform_instances(local, matrices):
    """World-space triangles and corner normals, each (k*T, 3, 3) float32, of ``local`` under
    k 4x4 matrices (instance-major order), all instances in one batch.

    Mirroring matrices (negative determinant) reverse the winding so that the geometric
    normal stays on the side of the shading normals.
    """
    m = np.asarray(matrices, np.float64).reshape(-1, 4, 4)
    n_mat, det = normal_matrices(m[:, :3, :3])
    if len(m) == 1 and np.array_equal(m[0], np.eye(4)):
        co, cn = local.co[None], local.corner_normals[None]
    else:
        rot_t = m[:, :3, :3].transpose(0, 2, 1).astype(np.float32)
        co = local.co @ rot_t + m[:, None, :3, 3].astype(np.float32)          # (k, V, 3)
        cn = local.corner_normals @ n_mat.transpose(0, 2, 1).astype(np.float32)  # (k, L, 3)
        cn /= np.maximum(np.sqrt(np.einsum("kij,kij->ki", cn, cn)), 1e-30)[..., None]
    tris = co[:, local.tri_verts]    # (k, T, 3, 3)
    nrms = cn[:, local.tri_loops]
    mirrored = det < 0
    if mirrored.any():
        tris[mirrored] = tris[mirrored][:, :, [0, 2, 1]]
        nrms[mirrored] = nrms[mirrored][:, :, [0, 2, 1]]
    return tris.reshape(-1, 3, 3), nrms.reshape(-1, 3, 3)


class InstanceGroups:
    """The distinct geometries of one export, each evaluated once, and the instances showing
    each, grouped by (geometry, slot -> material rows) so that a group is one batched transform."""

    def __init__(self):
        self.meshes = {}   # geometry key -> LocalMesh or None (empty / failed)
        self.groups = {}   # (geometry key, material rows) -> ([4x4 matrices], [object indices])

    def local_mesh(self, obj):
        """``(geometry key, LocalMesh or None)`` of an evaluated object. A failure raises on the
        first instance only; later instances of that geometry get None."""
        key = geometry_key(obj)
        if key not in self.meshes:
            self.meshes[key] = None  # a failure below is reported once, not per instance
            self.meshes[key] = evaluate_object_mesh(obj)
        return key, self.meshes[key]

    def add(self, key, slots, matrix, object_index):
        """One instance of geometry ``key`` with material rows ``slots`` at a 4x4 float64 matrix."""
        group = self.groups.setdefault((key, slots), ([], []))
        group[0].append(matrix)
        group[1].append(object_index)

    def fill(self, model):
        """Set the model's triangles, normals, material and object indices from every group."""
        tris, nrms, mats, objs = [], [], [], []
        for (key, slots), (matrices, obj_indices) in self.groups.items():
            local = self.meshes[key]
            t, n = transform_instances(local, matrices)
            lut = np.asarray(slots, np.int32)
            mat = lut[np.clip(local.slot, 0, len(lut) - 1)]
            tris.append(t)
            nrms.append(n)
            mats.append(np.tile(mat, len(matrices)))
            objs.append(np.repeat(np.asarray(obj_indices, np.int32), len(mat)))
        if tris:
            tri, nrm, mat, obj, nonfinite, degenerate = clean_geometry(
                _concat(tris, np.float32), _concat(nrms, np.float32), _concat(mats, np.int32),
                _concat(objs, np.int32))
            if nonfinite or degenerate:
                model.messages.append(f"Dropped {nonfinite} triangle(s) with non-finite coordinates and "
                                      f"{degenerate} zero-area triangle(s)")
            model.triangles, model.normals = tri, nrm
            model.material_index, model.object_index = mat.astype(np.int32), obj.astype(np.int32)
        if model.triangle_count == 0:
            model.messages.append("Scene has no renderable geometry")


def _concat(chunks, dtype):
    joined = chunks[0] if len(chunks) == 1 else np.concatenate(chunks)
    return joined.astype(dtype, copy=False)
