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
every instance. One bad object, world or camera never stops the export; it is skipped with a
message in ``SceneModel.messages``. Supported Blender versions: 4.2 .. 5.0.
"""
from __future__ import annotations

import numpy as np

from ...scene import SceneModel
from .camera import camera_from_object, camera_from_view, render_resolution, scene_camera
from .geometry import GEOMETRY_TYPES, InstanceGroups
from .lights import object_light_row
from .materials import MaterialTable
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
    world = depsgraph.scene_eval.world
    try:
        model.world, model.environment = world_background(world, ex.materials.images, model.messages)
    except Exception as exc:
        model.messages.append(f"World '{world.name}' skipped: {type(exc).__name__}: {exc}")
    if camera:
        model.camera = scene_camera(depsgraph, model.messages)
    return model


class _Exporter:
    """Walks ``depsgraph.object_instances`` once, then builds the triangle arrays."""

    def __init__(self, depsgraph, kept_images=None):
        self.depsgraph = depsgraph
        self.model = SceneModel()
        self.geometry = InstanceGroups()
        self.materials = MaterialTable(self.model, kept_images)

    def visit(self, inst):
        """Add one depsgraph instance (a light or a mesh-like object); report it if it fails."""
        name = "?"
        try:
            if not inst.show_self:
                return
            obj = inst.object
            name = obj.name
            if obj.type == "LIGHT":
                row = object_light_row(obj, inst.matrix_world)
                if row is not None:
                    self.model.lights.add(**row)
            elif obj.type in GEOMETRY_TYPES:
                self.add_geometry(obj, inst)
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

    def finish_geometry(self):
        self.geometry.fill(self.model)
