"""Blender depsgraph -> :class:`~ilv_engine.scene.SceneModel`.

The only code that reads scene data from bpy, and it only *reads*: the model holds plain numpy
arrays, lists and strings. ``bpy`` is never imported at module level, so the package can be
imported (and its pure helpers tested) without Blender. One job per module:

* :mod:`.geometry`  meshes, instances, transforms, the per-object geometry key, the per-corner
  attributes (UV maps, tangents, Generated, Object) the materials' graphs read
* :mod:`.materials` material datablocks reduced to the method's BSDF inputs, or shader graphs
  (:mod:`.graphs`) with a constant row, on the tree readers of :mod:`.nodes`
* :mod:`.images`    image datablocks -> ``ImageTexture``, each once (``SceneModel.images``)
* :mod:`.lights`    light rows (area light fields included)
* :mod:`.world`     the world's background radiance, or an image / sky environment
* :mod:`.camera`    the scene camera, camera objects, viewport matrices, the render resolution
* :mod:`.values`    the finite / clamped / colour / vector / matrix readers they share

:func:`export_scene` walks ``depsgraph.object_instances`` once: every visible mesh-like object and
every instance. Coordinates are measured from ``SceneModel.origin`` (zero unless the scene lies
far from the world origin: see ``scene.recentred_origin``); cameras made for the model (the
viewport's, the operators') take ``Camera.relative_to(model.origin)``. One bad object, world or camera never stops the export; it is skipped with a
message in ``SceneModel.messages``. What Cycles renders and this exporter cannot (hair Curves
objects and particle hair, point clouds, volume objects, lights of negative power, a material's
Volume shader or Displacement) is left out with one message per kind that names them
(:class:`LeftOut`), never silently. Supported Blender versions: 4.2 .. 5.0.
"""
from __future__ import annotations

import numpy as np

from ...scene import SceneModel
from .camera import camera_from_object, camera_from_view, render_resolution, scene_camera
from .geometry import GEOMETRY_TYPES, InstanceGroups, particle_hair
from .lights import object_light_row
from .materials import MaterialTable
from .values import finite
from .world import world_background

__all__ = ["export_scene", "render_resolution", "camera_from_object", "camera_from_view"]


def export_scene(depsgraph, camera=True, kept_images=None) -> SceneModel:
    """Read an (evaluated) depsgraph into a :class:`SceneModel`. Never raises for one bad object.

    ``kept_images``: a dict kept by the caller between exports (the viewport) in which converted
    images stay (see :class:`.images.ImageCache`); None: every image is read."""
    ex = _Exporter(depsgraph, kept_images)
    for inst in depsgraph.object_instances:
        ex.visit(inst)
    ex.finish_geometry()
    model = ex.model
    model.messages.extend(ex.left_out.messages())
    world = depsgraph.scene_eval.world
    try:
        model.world, model.environment = world_background(world, ex.materials.images, model.messages)
    except Exception as exc:
        model.messages.append(f"World '{world.name}' skipped: {type(exc).__name__}: {exc}")
    if camera:
        model.camera = scene_camera(depsgraph, model.messages)
        if model.camera is not None:
            model.camera = model.camera.relative_to(model.origin)
    return model


class LeftOut:
    """What an export leaves out, by kind: one message per kind naming each datablock once, e.g.
    "2 hair objects ('A', 'B') are not rendered: hair curves are not supported"."""

    # kind -> (noun for one, noun for several, why)
    KINDS = {
        "CURVES": ("hair object", "hair objects", "hair curves are not supported"),
        "particle hair": ("particle hair system", "particle hair systems",
                          "hair is not supported"),
        "POINTCLOUD": ("point cloud object", "point cloud objects", "point clouds are not supported"),
        "VOLUME": ("volume object", "volume objects", "volumes are not supported"),
        "negative light": ("light with negative power", "lights with negative power",
                           "negative lights (which take light away in Cycles) are not supported"),
        "Volume": ("material Volume shader", "material Volume shaders",
                   "volumes are not supported (a material with only a Volume shader is left transparent)"),
        "Displacement": ("material Displacement", "material Displacements",
                         "displacement and bump through the Material Output are not supported"),
    }
    SHOWN = 5  # names listed per message; the rest are counted

    def __init__(self):
        self.names = {}   # kind -> {name: None} (insertion-ordered, each name once)

    def add(self, kind, name):
        """Note that ``name`` (an object, material, light...) of ``kind`` (a key of KINDS) is left out."""
        self.names.setdefault(kind, {})[name] = None

    def messages(self):
        """One message per kind, in the order the kinds were met."""
        out = []
        for kind, names in self.names.items():
            one, several, why = self.KINDS[kind]
            names = list(names)
            listed = ", ".join(f"'{n}'" for n in names[:self.SHOWN])
            if len(names) > self.SHOWN:
                listed += f" and {len(names) - self.SHOWN} more"
            noun, verb = (one, "is") if len(names) == 1 else (several, "are")
            out.append(f"{len(names)} {noun} ({listed}) {verb} not rendered: {why}")
        return out


class _Exporter:
    """Walks ``depsgraph.object_instances`` once, then builds the triangle arrays."""

    def __init__(self, depsgraph, kept_images=None):
        self.depsgraph = depsgraph
        self.model = SceneModel()
        self.geometry = InstanceGroups()
        self.left_out = LeftOut()
        self.materials = MaterialTable(self.model, self.left_out, kept_images)
        self.emitters = set()   # original objects whose particle systems were looked at
        self.for_render = getattr(depsgraph, "mode", "VIEWPORT") == "RENDER"
        self.light_rows = []

    def visit(self, inst):
        """Add one depsgraph instance (a light or a mesh-like object); report it if it fails."""
        name = "?"
        try:
            obj = inst.object
            name = obj.name
            if not inst.show_self:   # a hidden emitter's hair still renders in Cycles
                if inst.show_particles and obj.type == "MESH":
                    self.look_for_hair(obj)
                return
            if obj.type == "LIGHT":
                row = object_light_row(obj, inst.matrix_world, self.model.messages)
                if row is not None:
                    self.light_rows.append(row)   # added once the model's origin is known
                elif finite(obj.data.energy, 0.0) < 0.0:
                    self.left_out.add("negative light", name)
            elif obj.type in GEOMETRY_TYPES:
                self.add_geometry(obj, inst)
            elif obj.type in LeftOut.KINDS:
                self.left_out.add(obj.type, name)
        except Exception as exc:  # one bad object never stops the export
            self.model.messages.append(f"Object '{name}' skipped: {type(exc).__name__}: {exc}")

    def add_geometry(self, obj, inst):
        slots = self.materials.slot_map(obj)
        keys = self.materials.attribute_keys(slots)
        key, local = self.geometry.local_mesh(obj, keys, self.model.messages)
        if local is None:
            return
        matrix = np.array(inst.matrix_world, np.float64)
        names = self.model.object_names
        names.append(f"{inst.parent.name}/{obj.name}" if inst.is_instance and inst.parent else obj.name)
        self.geometry.add(key, slots, matrix, len(names) - 1, keys)
        self.look_for_hair(obj)

    def look_for_hair(self, obj):
        """Note the particle hair systems of an object (once per original object)."""
        key = obj.original.as_pointer()
        if key not in self.emitters:
            self.emitters.add(key)
            for system in particle_hair(obj, self.for_render):
                self.left_out.add("particle hair", f"{obj.name} > {system}")

    def finish_geometry(self):
        """The triangles (which set the model's origin), then the lights measured from it."""
        self.geometry.fill(self.model)
        for row in self.light_rows:
            try:
                row["position"] = np.asarray(row["position"], np.float64) - self.model.origin
                self.model.lights.add(**row)
            except Exception as exc:  # one bad light never stops the export
                self.model.messages.append(f"Object '{row.get('name', '?')}' skipped: {type(exc).__name__}: {exc}")
