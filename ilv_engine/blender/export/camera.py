"""Blender cameras and viewports -> :class:`~ilv_engine.scene.Camera`.

The scene camera at the render resolution (F12 and the command line), any camera object at a
given size (operators), and a 3D viewport's view and window matrices (the interactive view).
Panoramic cameras render as perspective ones, with a message.
"""
from __future__ import annotations

import numpy as np

from ...scene import Camera
from .values import mat4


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
    # inverted in float64: mathutils inverts in float32, which far from the origin (1e6 m) puts the
    # view's translation a float32 step (6 cm) off before SceneModel.origin is taken out of it
    view = np.linalg.inv(mat4(cam_obj.matrix_world.normalized()))
    cam_type = cam_obj.data.type
    if cam_type == "PANO" and messages is not None:
        messages.append(f"Camera '{cam_obj.name}': panoramic cameras are not supported; "
                        "rendering it as a perspective camera")
    return Camera(view, mat4(proj), int(width), int(height), cam_type == "ORTHO")


def camera_from_view(view_matrix, window_matrix, width, height, is_perspective) -> Camera:
    """A :class:`Camera` from a viewport's ``RegionView3D.view_matrix`` / ``window_matrix``."""
    return Camera(mat4(view_matrix), mat4(window_matrix), int(width), int(height),
                  not bool(is_perspective))


def scene_camera(depsgraph, messages):
    """The scene's active camera at the render resolution, or None (with a message)."""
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
