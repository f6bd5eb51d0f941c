"""World datablock -> the background radiance of :class:`~ilv_engine.scene.SceneModel`.

A Background or Emission node on the World Output gives colour x strength; no node tree or no
output gives the world colour; an unconnected Surface gives black, as in Cycles. Any other shader,
a muted one or a linked input falls back to the world colour with a message.
"""
from __future__ import annotations

import numpy as np

from .materials import emitter
from .nodes import Unsupported, node_tree_in_use, surface_node
from .values import EMISSION_MAX, rgb


def world_radiance(world, messages):
    """Background radiance (float32[3]) of a World datablock (None -> black)."""
    if world is None:
        return np.zeros(3, np.float32)
    fallback = np.asarray(rgb(world.color, (0.05, 0.05, 0.05), 0.0, EMISSION_MAX), np.float32)
    tree = node_tree_in_use(world)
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
        return np.asarray(emitter(node)["emission"], np.float32)
    except Unsupported as exc:
        messages.append(f"World '{world.name}': {exc}; using the world colour")
        return fallback
