"""Evaluated geometry -> the world-space triangle arrays of :class:`~ilv_engine.scene.SceneModel`.

Each distinct evaluated geometry (see :func:`geometry_key`) is turned into local arrays once
(``to_mesh`` / ``to_mesh_clear``, ``foreach_get`` only) and the instances sharing it are
transformed together with numpy (:func:`transform_instances`). Corner normals come from
``Mesh.corner_normals`` (Blender 4.1+). Non-finite and zero-area triangles are dropped by
:func:`~ilv_engine.scene.clean_geometry`, with a message that counts them; the per-corner
attributes the materials' graphs read (``SceneModel.attributes``: UV maps, tangents, Generated and
Object coordinates, see :func:`read_attributes`) go through it beside them.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...scene import clean_geometry, recentred_origin

GEOMETRY_TYPES = frozenset({"MESH", "CURVE", "SURFACE", "META", "FONT"})


@dataclass
class LocalMesh:
    """One evaluated geometry in object space."""

    co: np.ndarray            # (V, 3) float32 vertex positions
    corner_normals: np.ndarray  # (L, 3) float32
    tri_verts: np.ndarray     # (T, 3) int32 into co
    tri_loops: np.ndarray     # (T, 3) int32 into corner_normals
    slot: np.ndarray          # (T,) int32 material slot
    # attribute key -> (array, domain): (L, C) float32 per corner ("corner") or (V, C) per vertex
    # ("point"); None when the mesh lacks it (its triangles read zeros)
    attributes: dict = field(default_factory=dict)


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


def evaluate_object_mesh(obj, keys=(), messages=None, local=None):
    """Local arrays of an evaluated object's final geometry with the attributes ``keys``;
    ``to_mesh`` is always cleared. With ``local`` given only the attributes it lacks are read into it."""
    try:
        mesh = obj.to_mesh()
        if mesh is None:
            return local
        if local is None:
            local = read_mesh(mesh)
        if local is not None:
            read_attributes(mesh, local, [k for k in keys if k not in local.attributes], obj.name,
                            messages if messages is not None else [])
        return local
    finally:
        obj.to_mesh_clear()


# --------------------------------------------------------------------------- corner attributes

def _uv_layer(mesh, name):
    """The UV map ``name`` of a mesh ('' = the render-active one), or None."""
    layers = mesh.uv_layers
    if name:
        return layers.get(name)
    return next((layer for layer in layers if layer.active_render), None)


def read_attributes(mesh, local, keys, owner, messages):
    """Read the attributes ``keys`` of a temporary (evaluated) mesh into ``local.attributes``:
    ``uv:<map>`` (C=2), ``tangent:<map>`` (C=4, ``calc_tangents`` on this temporary mesh: tangent +
    bitangent sign), ``generated`` (the texture space -> [0, 1]^3), ``object`` (local position).
    A missing UV map gives None (zeros) and a message; non-finite UVs become 0, with a message."""
    loops = len(mesh.loops)
    for key in keys:
        kind, _, name = key.partition(":")
        value = None
        if kind in ("uv", "tangent"):
            layer = _uv_layer(mesh, name)
            label = f"UV map '{name}'" if name else "UV map"
            if layer is None:
                messages.append(f"Object '{owner}' has no {label}; textures read (0, 0) there")
            elif kind == "uv":
                uv = _foreach(layer.uv, "vector", 2 * loops, np.float32).reshape(-1, 2)
                bad = ~np.isfinite(uv)
                if bad.any():
                    uv[bad] = 0.0
                    messages.append(f"Object '{owner}': {int(bad.any(axis=1).sum())} non-finite "
                                    f"coordinate(s) in {label} '{layer.name}' replaced by 0")
                value = (uv, "corner")
            else:
                value = (_tangents(mesh, layer, local, owner, messages), "corner")
        elif kind == "generated":
            value = (_generated(mesh, local.co), "point")
        elif kind == "object":
            value = (local.co, "point")
        local.attributes[key] = value


def _tangents(mesh, layer, local, owner, messages):
    """(L, 4) float32 tangent + bitangent sign of a UV map: Blender's MikkTSpace (``calc_tangents``)
    on tris and quads; per-triangle UV derivatives where the mesh has n-gons (with a message)."""
    loops = len(mesh.loops)
    try:
        mesh.calc_tangents(uvmap=layer.name)
    except RuntimeError:
        messages.append(f"Object '{owner}' has n-gons: its tangents for UV map '{layer.name}' are "
                        "per triangle, not MikkTSpace")
        uv = _foreach(layer.uv, "vector", 2 * loops, np.float32).reshape(-1, 2)
        return triangle_tangents(local, np.nan_to_num(uv))
    out = np.empty((loops, 4), np.float32)
    out[:, :3] = _foreach(mesh.loops, "tangent", 3 * loops, np.float32).reshape(-1, 3)
    out[:, 3] = _foreach(mesh.loops, "bitangent_sign", loops, np.float32)
    return out


def triangle_tangents(local, uv):
    """(L, 4) per-corner tangents from each triangle's UV derivatives, orthogonal to the corner
    normal, with the bitangent sign of the UV winding (the fallback for n-gon meshes)."""
    p = local.co[local.tri_verts].astype(np.float64)
    t = uv[local.tri_loops].astype(np.float64)
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d1, d2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    inv = np.where(np.abs(det) > 1e-20, 1.0 / np.where(det == 0, 1.0, det), 0.0)
    tangent = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * inv[:, None]
    bitangent = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * inv[:, None]
    out = np.zeros((len(local.corner_normals), 4), np.float32)
    n = local.corner_normals[local.tri_loops].astype(np.float64)         # (T, 3, 3)
    tc = tangent[:, None] - n * np.einsum("tj,tcj->tc", tangent, n)[..., None]
    tc /= np.maximum(np.linalg.norm(tc, axis=2, keepdims=True), 1e-30)
    sign = np.where(np.einsum("tcj,tj->tc", np.cross(n, tc), bitangent) < 0, -1.0, 1.0)
    out[local.tri_loops.ravel(), :3] = tc.reshape(-1, 3)
    out[local.tri_loops.ravel(), 3] = sign.ravel()
    return out


def _generated(mesh, co):
    """(V, 3) Generated coordinates: the texture space (Blender's auto texture space is the
    bounding box; a flat axis gets size 1, as Blender sets it) mapped to [0, 1]^3."""
    loc = np.array(getattr(mesh, "texspace_location", (0.0, 0.0, 0.0)), np.float32)
    size = np.array(getattr(mesh, "texspace_size", (1.0, 1.0, 1.0)), np.float32)
    if getattr(mesh, "use_auto_texspace", True) and len(co):
        lo, hi = co.min(axis=0), co.max(axis=0)
        loc, size = (lo + hi) / 2, (hi - lo) / 2
        size = np.where(size == 0, 1.0, np.maximum(size, 1e-5)).astype(np.float32)
    return ((co - (loc - size)) / (2 * size)).astype(np.float32)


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


def particle_hair(obj, for_render):
    """Names of an object's particle systems that Cycles renders as hair strands (Hair systems
    shown as Path, their modifier enabled for the render or the viewport): none is exported."""
    names = []
    for mod in obj.modifiers:
        if mod.type != "PARTICLE_SYSTEM" or not (mod.show_render if for_render else mod.show_viewport):
            continue
        settings = mod.particle_system.settings
        if settings is not None and settings.type == "HAIR" and settings.render_type == "PATH":
            names.append(mod.particle_system.name)
    return names


# --------------------------------------------------------------------------- instances

def normal_matrices(r):
    """Normal matrices of a (k, 3, 3) stack: the inverse transposes up to a positive factor
    (cofactor matrix x sign(det)), defined for singular matrices too; and the determinants."""
    a, b, c = r[:, :, 0], r[:, :, 1], r[:, :, 2]
    cof = np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)], axis=2)
    det = np.einsum("ki,ki->k", a, cof[:, :, 0])
    return cof * np.where(det < 0, -1.0, 1.0)[:, None, None], det


def transform_instances(local, matrices, origin=None):
    """World-space triangles and corner normals, each (k*T, 3, 3) float32, of ``local`` under
    k 4x4 matrices (instance-major order), all instances in one batch; positions are measured
    from ``origin`` (``SceneModel.origin``; None or zero: from the world origin, in float32 as
    before; else the transform runs in float64, so that the offset from a far origin keeps
    float32's precision).

    Mirroring matrices (negative determinant) reverse the winding so that the geometric
    normal stays on the side of the shading normals.
    """
    m = np.asarray(matrices, np.float64).reshape(-1, 4, 4)
    n_mat, det = normal_matrices(m[:, :3, :3])
    shifted = origin is not None and np.asarray(origin).any()
    if shifted:
        co = (local.co.astype(np.float64) @ m[:, :3, :3].transpose(0, 2, 1)
              + (m[:, None, :3, 3] - np.asarray(origin, np.float64))).astype(np.float32)
    elif len(m) == 1 and np.array_equal(m[0], np.eye(4)):
        co = local.co[None]
    else:
        rot_t = m[:, :3, :3].transpose(0, 2, 1).astype(np.float32)
        co = local.co @ rot_t + m[:, None, :3, 3].astype(np.float32)          # (k, V, 3)
    if len(m) == 1 and np.array_equal(m[0], np.eye(4)):
        cn = local.corner_normals[None]
    else:
        cn = local.corner_normals @ n_mat.transpose(0, 2, 1).astype(np.float32)  # (k, L, 3)
        cn /= np.maximum(np.sqrt(np.einsum("kij,kij->ki", cn, cn)), 1e-30)[..., None]
    tris = co[:, local.tri_verts]    # (k, T, 3, 3)
    nrms = cn[:, local.tri_loops]
    mirrored = det < 0
    if mirrored.any():
        tris[mirrored] = tris[mirrored][:, :, [0, 2, 1]]
        nrms[mirrored] = nrms[mirrored][:, :, [0, 2, 1]]
    return tris.reshape(-1, 3, 3), nrms.reshape(-1, 3, 3)


ATTRIBUTE_WIDTH = {"uv": 2, "tangent": 4, "generated": 3, "object": 3}


def instance_attribute(local, key, matrices):
    """Attribute ``key`` of ``local`` at each triangle corner of k instances: (k*T, 3, C) float32,
    corners in the order :func:`transform_instances` gives them (mirrored instances reversed).
    Tangents are turned by each instance's 3x3 matrix (and the bitangent sign flipped where it
    mirrors); zeros where the mesh lacks the attribute."""
    width = ATTRIBUTE_WIDTH[key.partition(":")[0]]
    m = np.asarray(matrices, np.float64).reshape(-1, 4, 4)
    k, tri_count = len(m), len(local.tri_verts)
    entry = local.attributes.get(key)
    if entry is None:
        return np.zeros((k * tri_count, 3, width), np.float32)
    data, domain = entry
    per_tri = data[local.tri_loops if domain == "corner" else local.tri_verts]   # (T, 3, C)
    det = np.linalg.det(m[:, :3, :3])
    if key.startswith("tangent:"):
        out = np.empty((k, tri_count, 3, 4), np.float32)
        xyz = per_tri[..., :3] @ m[:, None, :3, :3].transpose(0, 1, 3, 2).astype(np.float32)  # (k, T, 3, 3)
        xyz /= np.maximum(np.linalg.norm(xyz, axis=-1, keepdims=True), 1e-30)
        out[..., :3] = xyz
        out[..., 3] = per_tri[None, ..., 3] * np.where(det < 0, -1.0, 1.0).astype(np.float32)[:, None, None]
    else:
        out = np.broadcast_to(per_tri, (k,) + per_tri.shape).copy()
    mirrored = det < 0
    if mirrored.any():
        out[mirrored] = out[mirrored][:, :, [0, 2, 1]]
    return out.reshape(-1, 3, width)


class InstanceGroups:
    """The distinct geometries of one export, each evaluated once, and the instances showing
    each, grouped by (geometry, slot -> material rows) so that a group is one batched transform."""

    def __init__(self):
        self.meshes = {}   # geometry key -> LocalMesh or None (empty / failed)
        self.groups = {}   # (geometry key, material rows) -> ([4x4 matrices], [object indices])
        self.keys = {}     # (geometry key, material rows) -> attribute keys its materials read

    def local_mesh(self, obj, keys=(), messages=None):
        """``(geometry key, LocalMesh or None)`` of an evaluated object, with the attributes
        ``keys``. A failure raises on the first instance only; later instances of that geometry
        get None. An instance whose materials read attributes the first one did not read them."""
        key = geometry_key(obj)
        if key not in self.meshes:
            self.meshes[key] = None  # a failure below is reported once, not per instance
            self.meshes[key] = evaluate_object_mesh(obj, keys, messages)
        else:
            local = self.meshes[key]
            if local is not None and any(k not in local.attributes for k in keys):
                evaluate_object_mesh(obj, keys, messages, local)
        return key, self.meshes[key]

    def add(self, key, slots, matrix, object_index, keys=()):
        """One instance of geometry ``key`` with material rows ``slots`` at a 4x4 float64 matrix;
        ``keys``: the attributes those materials read."""
        group = self.groups.setdefault((key, slots), ([], []))
        group[0].append(matrix)
        group[1].append(object_index)
        self.keys[(key, slots)] = tuple(keys)

    def bounds(self):
        """World bounds (lo, hi) float64 of every instance (its local box's corners under its
        matrix); None without geometry."""
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for (key, _slots), (matrices, _objs) in self.groups.items():
            co = self.meshes[key].co
            co = co[np.isfinite(co).all(axis=1)]  # a NaN vertex is dropped later, with its triangles
            if not len(co):
                continue
            a, b = co.min(axis=0).astype(np.float64), co.max(axis=0).astype(np.float64)
            corners = np.array([[(a, b)[i >> k & 1][k] for k in range(3)] for i in range(8)])  # (8, 3)
            m = np.asarray(matrices, np.float64).reshape(-1, 4, 4)
            world = corners @ m[:, :3, :3].transpose(0, 2, 1) + m[:, None, :3, 3]               # (k, 8, 3)
            world = world.reshape(-1, 3)
            world = world[np.isfinite(world).all(axis=1)]
            if len(world):
                lo, hi = np.minimum(lo, world.min(axis=0)), np.maximum(hi, world.max(axis=0))
        return (lo, hi) if np.isfinite(lo).all() else None

    def fill(self, model):
        """Set the model's origin (``scene.recentred_origin`` of the instances' bounds), triangles,
        normals, material and object indices and attributes from every group."""
        box = self.bounds()
        model.origin = recentred_origin(*box) if box is not None else np.zeros(3, np.float64)
        names = sorted(set().union(*self.keys.values())) if self.keys else []
        tris, nrms, mats, objs = [], [], [], []
        attrs = {name: [] for name in names}
        for (key, slots), (matrices, obj_indices) in self.groups.items():
            local = self.meshes[key]
            t, n = transform_instances(local, matrices, model.origin)
            lut = np.asarray(slots, np.int32)
            mat = lut[np.clip(local.slot, 0, len(lut) - 1)]
            tris.append(t)
            nrms.append(n)
            mats.append(np.tile(mat, len(matrices)))
            objs.append(np.repeat(np.asarray(obj_indices, np.int32), len(mat)))
            wanted = self.keys[(key, slots)]
            for name in names:
                if name in wanted:
                    attrs[name].append(instance_attribute(local, name, matrices))
                else:
                    width = ATTRIBUTE_WIDTH[name.partition(":")[0]]
                    attrs[name].append(np.zeros((len(t), 3, width), np.float32))
        if tris:
            tri, nrm, mat, obj, *extra, nonfinite, degenerate = clean_geometry(
                _concat(tris, np.float32), _concat(nrms, np.float32), _concat(mats, np.int32),
                _concat(objs, np.int32), *(_concat(attrs[name], np.float32) for name in names))
            if nonfinite or degenerate:
                model.messages.append(f"Dropped {nonfinite} triangle(s) with non-finite coordinates and "
                                      f"{degenerate} zero-area triangle(s)")
            model.triangles, model.normals = tri, nrm
            model.material_index, model.object_index = mat.astype(np.int32), obj.astype(np.int32)
            model.attributes = dict(zip(names, extra))
        if model.triangle_count == 0:
            model.messages.append("Scene has no renderable geometry")


def _concat(chunks, dtype):
    joined = chunks[0] if len(chunks) == 1 else np.concatenate(chunks)
    return joined.astype(dtype, copy=False)
