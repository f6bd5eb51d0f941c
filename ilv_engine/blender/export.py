"""Blender depsgraph -> :class:`~ilv_engine.scene.SceneModel`.

This is the only core module that reads bpy data, and it only *reads*: the
output holds plain numpy arrays, lists and strings. ``bpy`` itself is never
imported at module level, so the module can be imported (and its pure helpers
tested) without Blender.

Geometry: every visible mesh-like object and every instance in
``depsgraph.object_instances``. Each distinct evaluated geometry is turned into
local arrays once (``to_mesh`` / ``to_mesh_clear``, ``foreach_get`` only) and the
instances sharing it are transformed together with numpy.

Blender version notes (4.2 .. 5.0): corner normals come from
``Mesh.corner_normals`` (4.1+); Principled BSDF socket names are the 4.0+ ones;
``Material.use_nodes`` / ``World.use_nodes`` are deprecated in 5.0 (node trees
are always used there) and are only read on older versions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..scene import (AREA, ELLIPSE, LIGHT_KIND_NAMES, POINT, RECTANGLE, SPOT, SUN, Camera,
                    SceneModel, clean_geometry)

GEOMETRY_TYPES = frozenset({"MESH", "CURVE", "SURFACE", "META", "FONT"})
DEFAULT_MATERIAL = "Default"
DEFAULT_COLOR = (0.8, 0.8, 0.8)
_EMISSION_MAX = 1e6


# --------------------------------------------------------------------------- entry points

def export_scene(depsgraph, camera=True) -> SceneModel:
    """Read an (evaluated) depsgraph into a :class:`SceneModel`. Never raises for one bad object."""
    ex = _Exporter(depsgraph)
    for inst in depsgraph.object_instances:
        ex.visit(inst)
    ex.finish_geometry()
    model = ex.model
    world = depsgraph.scene_eval.world
    try:
        model.world = world_radiance(world, model.messages)
    except Exception as exc:
        model.messages.append(f"World '{world.name}' skipped: {type(exc).__name__}: {exc}")
    if camera:
        model.camera = _scene_camera(depsgraph, model.messages)
    return model


def render_resolution(scene):
    """Render size in pixels (resolution x percentage / 100, as Blender rounds it)."""
    r = scene.render
    pct = r.resolution_percentage
    return max(1, r.resolution_x * pct // 100), max(1, r.resolution_y * pct // 100)


def camera_from_object(cam_obj, depsgraph, width, height, messages=None) -> Camera:
    """A :class:`Camera` from an evaluated camera object at ``width`` x ``height`` pixels.

    ``calc_matrix_camera`` applies sensor fit, shift, clipping and pixel aspect. The
    view matrix ignores the object's scale, as Blender's renderers do.
    """
    render = depsgraph.scene_eval.render
    proj = cam_obj.calc_matrix_camera(depsgraph, x=int(width), y=int(height),
                                      scale_x=render.pixel_aspect_x, scale_y=render.pixel_aspect_y)
    view = cam_obj.matrix_world.normalized().inverted()
    cam_type = cam_obj.data.type
    if cam_type == "PANO" and messages is not None:
        messages.append(f"Camera '{cam_obj.name}': panoramic cameras are not supported; "
                        "rendering it as a perspective camera")
    return Camera(_mat4(view), _mat4(proj), int(width), int(height), cam_type == "ORTHO")


def camera_from_view(view_matrix, window_matrix, width, height, is_perspective) -> Camera:
    """A :class:`Camera` from a viewport's ``RegionView3D.view_matrix`` / ``window_matrix``."""
    return Camera(_mat4(view_matrix), _mat4(window_matrix), int(width), int(height),
                  not bool(is_perspective))


# --------------------------------------------------------------------------- small helpers

def _mat4(m):
    a = np.array(m, dtype=np.float64)
    if a.shape != (4, 4):
        raise ValueError(f"expected a 4x4 matrix, got shape {a.shape}")
    return a


def _unit(v, fallback):
    v = np.asarray(v, np.float64)
    n = float(np.linalg.norm(v))
    if not math.isfinite(n) or n < 1e-12:
        return np.asarray(fallback, np.float64)
    return v / n


def _finite(value, default):
    try:
        v = float(value)
    except (TypeError, ValueError):
        return float(default)
    return v if math.isfinite(v) else float(default)


def _clamped(value, default, lo, hi):
    return min(max(_finite(value, default), lo), hi)


def _rgb(value, default, lo=0.0, hi=1.0):
    vals = list(value)[:3] if value is not None else []
    if len(vals) < 3:
        return tuple(float(d) for d in default)
    return tuple(_clamped(v, d, lo, hi) for v, d in zip(vals, default))


def _blender_version():
    try:
        import bpy
        return tuple(bpy.app.version)
    except Exception:  # pragma: no cover - outside Blender
        return (5, 0, 0)


def _node_tree_in_use(idblock):
    """The node tree Blender renders ``idblock`` (material / world) with, or None."""
    tree = getattr(idblock, "node_tree", None)
    if tree is None:
        return None
    if _blender_version() < (5, 0, 0) and not getattr(idblock, "use_nodes", True):
        return None
    return tree


# --------------------------------------------------------------------------- node reduction

def output_node(tree, output_type):
    """The output node Cycles uses: target ALL or CYCLES, exact target and active output preferred."""
    candidates = [n for n in tree.nodes
                  if n.type == output_type and getattr(n, "target", "ALL") in ("ALL", "CYCLES")]
    if not candidates:
        return None
    return max(candidates, key=lambda n: (n.target == "CYCLES", bool(n.is_active_output)))


def _live_link(socket):
    for link in socket.links:
        if not link.is_muted and link.is_valid:
            return link
    return None


def is_linked(socket):
    return _live_link(socket) is not None


def linked_node(socket):
    """The node feeding ``socket``, following reroutes; None when unconnected."""
    seen = 0
    while socket is not None and seen < 256:
        link = _live_link(socket)
        if link is None:
            return None
        node = link.from_node
        if node.type != "REROUTE":
            return node
        socket = node.inputs[0] if node.inputs else None
        seen += 1
    return None


def surface_node(tree, output_type):
    """(output found, shader node or None) for the tree's Surface output."""
    out = output_node(tree, output_type)
    if out is None:
        return False, None
    surface = out.inputs.get("Surface")
    return True, (linked_node(surface) if surface is not None else None)


class _Unsupported(Exception):
    """A material the reduction cannot express; the message says why."""


def _input(node, name):
    sock = node.inputs.get(name)
    if sock is None:
        raise _Unsupported(f"{node.bl_label} has no input '{name}'")
    if is_linked(sock):
        raise _Unsupported(f"input '{name}' of {node.bl_label} is linked (textures and "
                           "node inputs are not supported)")
    return sock.default_value


def _principled(node):
    strength = _finite(_input(node, "Emission Strength"), 0.0)
    emission = (0.0, 0.0, 0.0)
    if strength != 0.0:
        ec = _rgb(_input(node, "Emission Color"), (0.0, 0.0, 0.0), 0.0, _EMISSION_MAX)
        emission = tuple(min(max(c * strength, 0.0), _EMISSION_MAX) for c in ec)
    return dict(base_color=_rgb(_input(node, "Base Color"), DEFAULT_COLOR),
                roughness=_clamped(_input(node, "Roughness"), 0.5, 0.0, 1.0),
                metallic=_clamped(_input(node, "Metallic"), 0.0, 0.0, 1.0),
                specular=_clamped(_input(node, "Specular IOR Level"), 0.5, 0.0, 1.0),
                transmission=_clamped(_input(node, "Transmission Weight"), 0.0, 0.0, 1.0),
                ior=_clamped(_input(node, "IOR"), 1.5, 1.0, 10.0),
                emission=emission)


def _emitter(node):
    strength = _clamped(_input(node, "Strength"), 1.0, 0.0, _EMISSION_MAX)
    color = _rgb(_input(node, "Color"), (1.0, 1.0, 1.0), 0.0, _EMISSION_MAX)
    return dict(base_color=(0.0, 0.0, 0.0), specular=0.0,
                emission=tuple(min(c * strength, _EMISSION_MAX) for c in color))


def _diffuse(node):
    return dict(base_color=_rgb(_input(node, "Color"), DEFAULT_COLOR), specular=0.0, roughness=1.0)


def _glossy(node):
    return dict(base_color=_rgb(_input(node, "Color"), DEFAULT_COLOR), metallic=1.0,
                roughness=_clamped(_input(node, "Roughness"), 0.5, 0.0, 1.0))


def _glass(node):
    return dict(base_color=_rgb(_input(node, "Color"), (1.0, 1.0, 1.0)), transmission=1.0,
                roughness=_clamped(_input(node, "Roughness"), 0.0, 0.0, 1.0),
                ior=_clamped(_input(node, "IOR"), 1.5, 1.0, 10.0))


_SHADERS = {
    "BSDF_PRINCIPLED": _principled,
    "BSDF_DIFFUSE": _diffuse,
    "BSDF_GLOSSY": _glossy,
    "BSDF_ANISOTROPIC": _glossy,  # before 4.0 a node of its own, since then the Glossy BSDF
    "BSDF_GLASS": _glass,
    "BSDF_REFRACTION": _glass,
    "EMISSION": _emitter,
    "BACKGROUND": _emitter,
}


def viewport_material(material):
    """The material's viewport colour as a plain diffuse surface."""
    return dict(base_color=_rgb(material.diffuse_color, DEFAULT_COLOR), specular=0.0, roughness=1.0)


def reduce_material(material):
    """``(Materials.add keyword arguments, warning or None)`` for one material datablock."""
    name = material.name
    tree = _node_tree_in_use(material)
    fallback = viewport_material(material)
    if tree is None:
        return fallback, f"Material '{name}' does not use nodes; using its viewport colour"
    found, node = surface_node(tree, "OUTPUT_MATERIAL")
    if not found:
        return fallback, f"Material '{name}' has no Material Output; using its viewport colour"
    if node is None:  # Cycles renders an unconnected Surface black
        return (dict(base_color=(0.0, 0.0, 0.0), specular=0.0),
                f"Material '{name}' has no Surface shader connected; rendering it black")
    reduce = _SHADERS.get(node.type)
    if reduce is None or node.mute:
        why = "a muted node" if node.mute else node.bl_label
        return fallback, f"Material '{name}': {why} is not supported; using its viewport colour"
    try:
        return reduce(node), None
    except _Unsupported as exc:
        return fallback, f"Material '{name}': {exc}; using its viewport colour"


def world_radiance(world, messages):
    """Background radiance (float32[3]) of a World datablock (None -> black)."""
    if world is None:
        return np.zeros(3, np.float32)
    fallback = np.asarray(_rgb(world.color, (0.05, 0.05, 0.05), 0.0, _EMISSION_MAX), np.float32)
    tree = _node_tree_in_use(world)
    if tree is None:
        return fallback
    found, node = surface_node(tree, "OUTPUT_WORLD")
    if not found:
        return fallback
    if node is None:
        return np.zeros(3, np.float32)
    if node.type not in ("BACKGROUND", "EMISSION") or node.mute:
        messages.append(f"World '{world.name}': {node.bl_label} is not supported; using the world colour")
        return fallback
    try:
        return np.asarray(_emitter(node)["emission"], np.float32)
    except _Unsupported as exc:
        messages.append(f"World '{world.name}': {exc}; using the world colour")
        return fallback


# --------------------------------------------------------------------------- lights

def light_row(light, matrix):
    """``Lights.add`` keyword arguments for a Light datablock at a 4x4 world matrix, or None
    when it emits nothing."""
    m = np.asarray(matrix, np.float64)
    color = np.array(_rgb(light.color, (1.0, 1.0, 1.0), 0.0, _EMISSION_MAX))
    if getattr(light, "use_temperature", False):  # 4.5+
        color = color * np.array(_rgb(light.temperature_color, (1.0, 1.0, 1.0)))
    energy = _finite(light.energy, 0.0) * 2.0 ** _clamped(getattr(light, "exposure", 0.0), 0.0, -64, 64)
    power = color * energy
    kind = LIGHT_KIND_NAMES.get(light.type)
    if kind is None or not np.isfinite(power).all() or power.max() <= 0.0:
        return None
    row = dict(kind=kind, position=m[:3, 3], direction=_unit(-m[:3, 2], (0, 0, -1)),
               axis_u=_unit(m[:3, 0], (1, 0, 0)), axis_v=_unit(m[:3, 1], (0, 1, 0)), power=power)
    if kind in (POINT, SPOT):
        row["radius"] = _clamped(light.shadow_soft_size, 0.0, 0.0, 1e6)
    if kind == SPOT:
        row["spot_size"] = _clamped(light.spot_size, math.pi / 4, 0.0, math.pi)
        row["spot_blend"] = _clamped(light.spot_blend, 0.15, 0.0, 1.0)
    if kind == SUN:
        row["angle"] = _clamped(light.angle, 0.0, 0.0, math.pi)
    if kind == AREA:
        _area_fields(light, m, row)
    return row


def _area_fields(light, m, row):
    size = _clamped(light.size, 1.0, 0.0, 1e6)
    size_y = _clamped(light.size_y, 1.0, 0.0, 1e6) if light.shape in ("RECTANGLE", "ELLIPSE") else size
    row["size_u"] = size * float(np.linalg.norm(m[:3, 0]))
    row["size_v"] = size_y * float(np.linalg.norm(m[:3, 1]))
    row["shape"] = ELLIPSE if light.shape in ("DISK", "ELLIPSE") else RECTANGLE
    if not getattr(light, "normalize", True):
        # Cycles: an un-normalized area light's power is per unit area.
        area = row["size_u"] * row["size_v"] * (math.pi / 4 if row["shape"] == ELLIPSE else 1.0)
        row["power"] = row["power"] * area


# --------------------------------------------------------------------------- geometry

@dataclass
class LocalMesh:
    """One evaluated geometry in object space."""

    co: np.ndarray            # (V, 3) float32 vertex positions
    corner_normals: np.ndarray  # (L, 3) float32
    tri_verts: np.ndarray     # (T, 3) int32 into co
    tri_loops: np.ndarray     # (T, 3) int32 into corner_normals
    slot: np.ndarray          # (T,) int32 material slot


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


class _Exporter:
    """Walks ``depsgraph.object_instances`` once, then builds the triangle arrays."""

    def __init__(self, depsgraph):
        self.depsgraph = depsgraph
        self.model = SceneModel()
        self.meshes = {}        # geometry key -> LocalMesh or None (empty / failed)
        self.groups = {}        # (geometry key, slot->material tuple) -> [matrices, object indices]
        self.materials = {}     # material key -> row in model.materials
        self.slot_maps = {}     # (object key, data key) -> tuple of material rows

    # ---- walking
    def visit(self, inst):
        name = "?"
        try:
            if not inst.show_self:
                return
            obj = inst.object
            name = obj.name
            if obj.type == "LIGHT":
                self.add_light(obj, inst)
            elif obj.type in GEOMETRY_TYPES:
                self.add_geometry(obj, inst)
        except Exception as exc:  # one bad object never stops the export
            self.model.messages.append(f"Object '{name}' skipped: {type(exc).__name__}: {exc}")

    def add_light(self, obj, inst):
        row = light_row(obj.data, inst.matrix_world)
        if row is not None:
            # Cycles: "Soft Falloff" (4.0+, default on) makes point/spot lights disks facing the
            # shaded point; lights are hidden from camera rays unless Visibility > Camera is on.
            row["soft_falloff"] = bool(getattr(obj.data, "use_soft_falloff", True))
            row["camera_visible"] = bool(getattr(obj, "visible_camera", False))
            self.model.lights.add(name=obj.name, **row)

    def add_geometry(self, obj, inst):
        key = _geometry_key(obj)
        if key not in self.meshes:
            self.meshes[key] = None  # a failure below is reported once, not per instance
            self.meshes[key] = evaluate_object_mesh(obj)
        local = self.meshes[key]
        if local is None:
            return
        slots = self.slot_map(obj)
        group = self.groups.setdefault((key, slots), ([], []))
        group[0].append(np.array(inst.matrix_world, np.float64))
        names = self.model.object_names
        names.append(f"{inst.parent.name}/{obj.name}" if inst.is_instance and inst.parent else obj.name)
        group[1].append(len(names) - 1)

    # ---- materials
    def slot_map(self, obj):
        key = (obj.original.as_pointer(), obj.data.as_pointer() if obj.data is not None else 0)
        cached = self.slot_maps.get(key)
        if cached is None:
            rows = tuple(self.material_row(slot.material) for slot in obj.material_slots)
            cached = self.slot_maps[key] = rows or (self.material_row(None),)
        return cached

    def material_row(self, material):
        key = None if material is None else material.original.as_pointer()
        row = self.materials.get(key)
        if row is not None:
            return row
        if material is None:
            row = self.model.materials.add(DEFAULT_MATERIAL, base_color=DEFAULT_COLOR, specular=0.0,
                                           roughness=1.0)
        else:
            values, warning = reduce_material(material)
            if warning:
                self.model.messages.append(warning)
            row = self.model.materials.add(material.name, **values)
        self.materials[key] = row
        return row

    # ---- arrays
    def finish_geometry(self):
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
        model = self.model
        if not tris:
            model.messages.append("Scene has no renderable geometry")
            return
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


def _geometry_key(obj):
    """Identity of an evaluated object's final geometry.

    An evaluated mesh object's ``data`` is its evaluated mesh (modifiers applied), shared by
    linked duplicates without modifiers and by every instance of it. Other types keep their
    curve/metaball data there, so their key also names the (original) object.
    """
    data = obj.data.as_pointer() if obj.data is not None else 0
    if obj.type == "MESH":
        return ("MESH", data)
    return (obj.type, obj.original.as_pointer(), data)


def _scene_camera(depsgraph, messages):
    scene = depsgraph.scene_eval
    cam = scene.camera
    if cam is None or cam.type != "CAMERA":
        messages.append("Scene has no camera")
        return None
    try:
        width, height = render_resolution(scene)
        return camera_from_object(cam.evaluated_get(depsgraph), depsgraph, width, height, messages)
    except Exception as exc:
        messages.append(f"Camera '{cam.name}' skipped: {type(exc).__name__}: {exc}")
        return None
