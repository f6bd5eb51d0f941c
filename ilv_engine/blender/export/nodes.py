"""Reading shader node trees the way Cycles does.

The node tree a material or world renders with, the output node Cycles picks, links followed
through reroutes (muted and invalid links ignored), and the unlinked value of a node input.
Shared by :mod:`.materials` and :mod:`.world`.

``Material.use_nodes`` / ``World.use_nodes`` are deprecated in Blender 5.0 (node trees are always
used there) and are only read on older versions.
"""
from __future__ import annotations

from ..compat import blender_version
from .values import finite


class Unsupported(Exception):
    """A node setup the reduction cannot express; the message says why."""


def node_tree_in_use(idblock):
    """The node tree Blender renders ``idblock`` (material / world) with, or None."""
    tree = getattr(idblock, "node_tree", None)
    if tree is None:
        return None
    if blender_version() < (5, 0, 0) and not getattr(idblock, "use_nodes", True):
        return None
    return tree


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


def live_link(socket):
    """The unmuted, valid link feeding ``socket``, or None. Blender marks a link that would close
    a node loop invalid; Cycles ignores such links, and so does the exporter."""
    return _live_link(socket)


def invalid_link(socket):
    """An unmuted link into ``socket`` that Blender marks invalid (a node loop or a type mismatch), or None."""
    for link in socket.links:
        if not link.is_muted and not link.is_valid:
            return link
    return None


def socket_value(socket):
    """An unlinked socket's default value as a plain constant: a float, or a tuple of floats
    (colours 4, vectors 3; non-finite components 0); None for closures and text sockets."""
    if not hasattr(socket, "default_value"):
        return None
    value = socket.default_value
    if isinstance(value, str):
        return None
    if isinstance(value, (bool, int, float)):
        return finite(value, 0.0)
    try:
        return tuple(finite(v, 0.0) for v in value)
    except TypeError:
        return None


def is_linked(socket):
    """Whether a live (unmuted, valid) link feeds ``socket``."""
    return _live_link(socket) is not None


def linked_output(socket):
    """``(node, output socket)`` feeding ``socket``, following reroutes; ``(None, None)`` when unconnected."""
    seen = 0
    while socket is not None and seen < 256:
        link = _live_link(socket)
        if link is None:
            return None, None
        node = link.from_node
        if node.type != "REROUTE":
            return node, link.from_socket
        socket = node.inputs[0] if node.inputs else None
        seen += 1
    return None, None


def linked_node(socket):
    """The node feeding ``socket``, following reroutes; None when unconnected."""
    return linked_output(socket)[0]


def surface_node(tree, output_type):
    """(output found, shader node or None) for the tree's Surface output."""
    out = output_node(tree, output_type)
    if out is None:
        return False, None
    surface = out.inputs.get("Surface")
    return True, (linked_node(surface) if surface is not None else None)


def input_value(node, name):
    """The default value of an unlinked input; :class:`Unsupported` when it is missing or linked."""
    sock = node.inputs.get(name)
    if sock is None:
        raise Unsupported(f"{node.bl_label} has no input '{name}'")
    if is_linked(sock):
        raise Unsupported(f"input '{name}' of {node.bl_label} is linked to a node setup that is not "
                          "supported there")
    return sock.default_value
