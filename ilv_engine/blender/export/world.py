"""World datablock -> the background of :class:`~ilv_engine.scene.SceneModel`.

A Background or Emission node on the World Output gives colour x strength (``model.world``); no
node tree or no output gives the world colour; an unconnected Surface gives black, as in Cycles.

An Environment Texture (equirectangular) on the Background's Color, its Vector unlinked or fed by
a Mapping node on Texture Coordinate > Generated (the view direction in a world), becomes
``model.environment = Environment.equirect(image, strength, rotation)``, the rotation being the
Mapping's Euler XYZ rotation as Cycles applies it to the direction (Point / Vector / Normal: R,
Texture: its inverse); ``model.world`` is then the map's mean radiance. A Sky Texture becomes an
analytic sky map (a horizon-to-zenith gradient with a glow around the sun) with a warning. Any
other shader or linked input, or a muted node, falls back to the world colour with a message. A
Volume shader on the World Output (fog) is not rendered, with a message.
"""
from __future__ import annotations

import math

import numpy as np

from ...environment import Environment
from ...textures.images import ImageTexture
from .materials import emitter, node_getter
from .nodes import (Unsupported, input_value, is_linked, linked_node, linked_output, node_tree_in_use, output_node,
                    surface_node)
from .values import EMISSION_MAX, clamped, finite, rgb

SKY_SIZE = (256, 128)  # width x height of the analytic sky map


def world_background(world, images, messages):
    """``(radiance float32[3], Environment or None)`` of a World datablock (None -> black).
    ``images``: the export's :class:`~.images.ImageCache`."""
    if world is None:
        return np.zeros(3, np.float32), None
    fallback = np.asarray(rgb(world.color, (0.05, 0.05, 0.05), 0.0, EMISSION_MAX), np.float32)
    tree = node_tree_in_use(world)
    if tree is None:
        return fallback, None
    out = output_node(tree, "OUTPUT_WORLD")
    volume = out.inputs.get("Volume") if out is not None else None
    if volume is not None and linked_node(volume) is not None:
        messages.append(f"World '{world.name}': its Volume shader is not rendered: volumes are not supported")
    found, node = surface_node(tree, "OUTPUT_WORLD")
    if not found:
        return fallback, None
    if node is None:
        return np.zeros(3, np.float32), None
    if node.type not in ("BACKGROUND", "EMISSION") or node.mute:
        messages.append(f"World '{world.name}': {node.bl_label} is not supported; using the world colour")
        return fallback, None
    try:
        color = node.inputs.get("Color")
        if color is not None and is_linked(color):
            env = _textured(node, color, images, messages, world.name)
            return np.asarray(env.strength * env.image.mean[:3], np.float32), env
        return np.asarray(emitter(node_getter(node))["emission"], np.float32), None
    except (Unsupported, ValueError) as exc:
        messages.append(f"World '{world.name}': {exc}; using the world colour")
        return fallback, None


def _textured(background, color, images, messages, world_name):
    """The Environment of a Background whose Color is an Environment or Sky Texture."""
    strength = clamped(input_value(background, "Strength"), 1.0, 0.0, EMISSION_MAX)
    tex, out = linked_output(color)
    if tex.mute or tex.type not in ("TEX_ENVIRONMENT", "TEX_SKY") or out.identifier != "Color":
        raise Unsupported(f"input 'Color' of {background.bl_label} is fed by "
                          f"{'a muted node' if tex.mute else repr(tex.name)} ({tex.type}), which is not supported")
    if tex.type == "TEX_SKY":
        messages.append(f"World '{world_name}': Sky Texture '{tex.name}' ({tex.sky_type}) is approximated "
                        "by a simple analytic sky (a gradient and a sun glow)")
        return Environment.equirect(sky_map(tex), strength)
    if tex.projection != "EQUIRECTANGULAR":
        raise Unsupported(f"Environment Texture '{tex.name}': {tex.projection} projection is not supported")
    rotation = _vector_rotation(tex, messages, world_name)
    image = images.texture(tex.image, f"World '{world_name}': Environment Texture '{tex.name}'")
    return Environment.equirect(image, strength, rotation, tex.interpolation)


def _vector_rotation(tex, messages, world_name):
    """The 3x3 matrix the Environment Texture's Vector applies to a world direction."""
    vector = tex.inputs.get("Vector")
    mapping, out = linked_output(vector) if vector is not None else (None, None)
    if mapping is None:
        return np.eye(3)
    if mapping.mute or mapping.type != "MAPPING":
        raise Unsupported(f"the Vector of Environment Texture '{tex.name}' is fed by '{mapping.name}' "
                          f"({mapping.type}); only a Mapping node on Texture Coordinate is supported")
    source, socket = linked_output(mapping.inputs["Vector"])
    if source is not None and (source.type != "TEX_COORD" or socket.identifier != "Generated"):
        raise Unsupported(f"Mapping '{mapping.name}' reads '{source.name}' ({source.type}); only "
                          "Texture Coordinate > Generated (or nothing) is supported")
    kind = mapping.vector_type
    fields = {"Rotation": None, "Location": None, "Scale": None}
    for name in fields:
        sock = mapping.inputs.get(name)
        if sock is None or not sock.enabled:
            continue
        if is_linked(sock):
            raise Unsupported(f"input '{name}' of Mapping '{mapping.name}' is linked")
        fields[name] = np.array([finite(v, 0.0) for v in sock.default_value], np.float64)
    r = euler_xyz(fields["Rotation"] if fields["Rotation"] is not None else np.zeros(3))
    loc, scale = fields["Location"], fields["Scale"]
    if loc is not None and kind in ("POINT", "TEXTURE") and np.abs(loc).max() > 0:
        messages.append(f"World '{world_name}': the Location of Mapping '{mapping.name}' is ignored "
                        "(the environment is infinitely far)")
    if scale is not None and (scale.min() <= 0 or np.ptp(scale) > 1e-6 * np.abs(scale).max()):
        messages.append(f"World '{world_name}': the non-uniform or non-positive Scale of Mapping "
                        f"'{mapping.name}' is ignored")
    return r.T if kind == "TEXTURE" else r


def euler_xyz(angles):
    """Blender's (and Cycles') XYZ Euler rotation matrix: Rz @ Ry @ Rx (X applied first)."""
    x, y, z = (float(a) for a in angles)
    cx, sx, cy, sy, cz, sz = math.cos(x), math.sin(x), math.cos(y), math.sin(y), math.cos(z), math.sin(z)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def sun_direction(sky):
    """The Sky Texture's unit sun direction (``sun_direction`` of Preetham / Hosek-Wilkie, else
    from the sun's elevation and rotation)."""
    if sky.sky_type in ("PREETHAM", "HOSEK_WILKIE"):
        d = np.array(sky.sun_direction, np.float64)
    else:
        el, rot = float(sky.sun_elevation), float(sky.sun_rotation)
        d = np.array([math.cos(el) * math.sin(rot), -math.cos(el) * math.cos(rot), math.sin(el)])
    n = np.linalg.norm(d)
    return d / n if np.isfinite(n) and n > 0 else np.array([0.0, 0.0, 1.0])


def sky_map(sky):
    """An equirectangular float :class:`ImageTexture` of a simple daylight sky: zenith blue to a
    bright horizon, a warm glow around the sun, a ground of the node's albedo below the horizon;
    overall brightness following the sun's elevation."""
    width, height = SKY_SIZE
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    phi = np.pi - 2.0 * np.pi * u                      # inverse of the equirect u (environment.py)
    theta = np.pi * (1.0 - v)                          # polar angle from the zenith; row 0 = bottom
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    d = np.stack(np.broadcast_arrays(st * np.cos(phi)[None], st * np.sin(phi)[None], ct), axis=-1)
    sun = sun_direction(sky)
    day = min(max(sun[2] + 0.1, 0.02), 1.0)
    z = np.clip(d[..., 2], 0.0, 1.0)[..., None]
    zenith, horizon = np.array([0.25, 0.45, 1.0]), np.array([0.85, 0.9, 1.0])
    t = (1.0 - z) ** 3
    color = zenith * (1.0 - t) + horizon * t
    cos_sun = np.clip(d @ sun, -1.0, 1.0)[..., None]
    color = color + np.array([1.0, 0.85, 0.6]) * (2.0 * np.exp((cos_sun - 1.0) * 40.0) + 0.3 * (1.0 + cos_sun) ** 2 / 4)
    albedo = clamped(getattr(sky, "ground_albedo", 0.3), 0.3, 0.0, 1.0)
    ground = np.full(3, 0.5 * albedo)
    color = np.where(d[..., 2:3] >= 0.0, color, ground) * day
    intensity = clamped(getattr(sky, "sun_intensity", 1.0), 1.0, 0.0, EMISSION_MAX)
    rgba = np.concatenate([color * (0.5 + 0.5 * intensity), np.ones((height, width, 1))], axis=-1)
    return ImageTexture.from_pixels(f"sky:{sky.name}", rgba.astype(np.float32).ravel(), width, height,
                                    is_float=True, srgb=False)
