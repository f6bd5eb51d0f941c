"""Building parts the stress-scene builders share (numpy shapes, no bpy): a room's inward panels.

A room is an axis-aligned box seen from inside: :func:`room_panels` gives its six faces as
``shapes.Shape`` quads whose normals point into the room, named as the builders name the objects
(``Floor``, ``Ceiling``, ``Wall -X`` ...), so each face can take its own material.
"""
import numpy as np

from .. import shapes

# face name -> (axis, side): the panel at lo[axis] (side 0) or hi[axis] (side 1)
FACES = {"Floor": (2, 0), "Ceiling": (2, 1), "Wall -X": (0, 0), "Wall +X": (0, 1),
         "Wall -Y": (1, 0), "Wall +Y": (1, 1)}


def room_panels(lo, hi, faces=tuple(FACES), metres_per_tile=1.0):
    """The named inward faces of the room box [lo, hi] (metres): {name: Shape}, each one quad whose
    normal points at the box centre, its uv the planar coordinates of its two in-plane axes."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    centre = 0.5 * (lo + hi)
    out = {}
    for name in faces:
        axis, side = FACES[name]
        u, v = [a for a in range(3) if a != axis]
        corners = np.empty((4, 3))
        corners[:, axis] = (lo, hi)[side][axis]
        corners[:, u] = (lo[u], hi[u], hi[u], lo[u])
        corners[:, v] = (lo[v], lo[v], hi[v], hi[v])
        out[name] = shapes.panel(corners, centre, np.eye(3)[u], np.eye(3)[v], metres_per_tile)
    return out
