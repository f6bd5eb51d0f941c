"""Light objects -> rows of :class:`~ilv_engine.scene.Lights`.

Blender's own values are kept (power in watts, sizes in metres, angles in radians); the core's
``ilv_engine/lights.py`` turns them into radiance with Cycles' conventions. Colour x temperature
(4.5+) x energy x 2^exposure gives the power; a light that emits nothing gives no row, and a
power beyond ``scene.LIGHT_POWER_MAX`` (what float32 shading holds) is clamped to it, with a message.
"""
from __future__ import annotations

import math

import numpy as np

from ...scene import AREA, ELLIPSE, LIGHT_KIND_NAMES, LIGHT_POWER_MAX, POINT, RECTANGLE, SPOT, SUN
from .values import EMISSION_MAX, clamped, finite, rgb, unit


def object_light_row(obj, matrix, messages=None):
    """``Lights.add`` keyword arguments (name included) for a light object shown at ``matrix``, or None.

    A power beyond ``LIGHT_POWER_MAX`` is clamped to it and said once per light in ``messages``."""
    row = light_row(obj.data, matrix)
    if row is None:
        return None
    peak = float(np.max(row["power"]))
    if peak > LIGHT_POWER_MAX:
        row["power"] = np.asarray(row["power"], np.float64) * (LIGHT_POWER_MAX / peak)  # the colour kept
        unit = "W/m^2" if row["kind"] == SUN else "W"
        line = (f"Light '{obj.name}': {peak:.3g} {unit} is beyond what float32 shading holds; "
                f"clamped to {LIGHT_POWER_MAX:.0e} {unit}")
        if messages is not None and line not in messages:
            messages.append(line)
    # Cycles: "Soft Falloff" (4.0+, default on) makes point/spot lights disks facing the
    # shaded point; lights are hidden from camera rays unless Visibility > Camera is on.
    row["soft_falloff"] = bool(getattr(obj.data, "use_soft_falloff", True))
    row["camera_visible"] = bool(getattr(obj, "visible_camera", False))
    row["name"] = obj.name
    return row


def light_row(light, matrix):
    """``Lights.add`` keyword arguments for a Light datablock at a 4x4 world matrix, or None
    when it emits nothing."""
    m = np.asarray(matrix, np.float64)
    color = np.array(rgb(light.color, (1.0, 1.0, 1.0), 0.0, EMISSION_MAX))
    if getattr(light, "use_temperature", False):  # 4.5+
        color = color * np.array(rgb(light.temperature_color, (1.0, 1.0, 1.0)))
    energy = finite(light.energy, 0.0) * 2.0 ** clamped(getattr(light, "exposure", 0.0), 0.0, -64, 64)
    power = color * energy
    kind = LIGHT_KIND_NAMES.get(light.type)
    if kind is None or not np.isfinite(power).all() or power.max() <= 0.0:
        return None
    row = dict(kind=kind, position=m[:3, 3], direction=unit(-m[:3, 2], (0, 0, -1)),
               axis_u=unit(m[:3, 0], (1, 0, 0)), axis_v=unit(m[:3, 1], (0, 1, 0)), power=power)
    if kind in (POINT, SPOT):
        row["radius"] = clamped(light.shadow_soft_size, 0.0, 0.0, 1e6)
    if kind == SPOT:
        row["spot_size"] = clamped(light.spot_size, math.pi / 4, 0.0, math.pi)
        row["spot_blend"] = clamped(light.spot_blend, 0.15, 0.0, 1.0)
    if kind == SUN:
        row["angle"] = clamped(light.angle, 0.0, 0.0, math.pi)
    if kind == AREA:
        _area_fields(light, m, row)
    return row


def _area_fields(light, m, row):
    """Size (scaled by the matrix's axes), shape and, for an un-normalized light, power x area."""
    size = clamped(light.size, 1.0, 0.0, 1e6)
    size_y = clamped(light.size_y, 1.0, 0.0, 1e6) if light.shape in ("RECTANGLE", "ELLIPSE") else size
    row["size_u"] = size * float(np.linalg.norm(m[:3, 0]))
    row["size_v"] = size_y * float(np.linalg.norm(m[:3, 1]))
    row["shape"] = ELLIPSE if light.shape in ("DISK", "ELLIPSE") else RECTANGLE
    if not getattr(light, "normalize", True):
        # Cycles: an un-normalized area light's power is per unit area.
        area = row["size_u"] * row["size_v"] * (math.pi / 4 if row["shape"] == ELLIPSE else 1.0)
        row["power"] = row["power"] * area
