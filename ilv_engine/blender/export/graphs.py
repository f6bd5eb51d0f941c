"""Shader node trees -> :class:`~ilv_engine.textures.graph.ShaderGraph`.

:class:`GraphBuilder` walks back from a Material Output's Surface the way Cycles reads a tree:
links through reroutes (muted and invalid links ignored, an invalid one reported), muted nodes
passing their internal link through (Blender's ``Node.internal_links``), node groups inlined
(Group Output -> the group's inner tree -> Group Input -> the group node's own inputs). Only
enabled input sockets that ``graph.SUPPORTED`` lists are read; an unlinked one becomes its
``default_value`` (colours 4-tuples, vectors 3-tuples). A node type or output socket outside
``SUPPORTED`` raises :class:`~.nodes.Unsupported` naming the node; a node loop raises
:class:`~ilv_engine.textures.graph.GraphError`.

:func:`attribute_keys` lists the per-corner attributes a graph reads (``SceneModel.attributes``
keys) and :func:`graph_constants` evaluates a graph at one point, every image replaced by its
mean colour, into the keyword arguments of ``Materials.add`` (the material's constant row).
"""
from __future__ import annotations

import numpy as np

from ...textures.closures import closure_leaves  # (importing closures registers its rows in graph.SUPPORTED)
from ...textures.graph import SUPPORTED, Evaluation, GraphError, GraphInputs, Link, Node, ShaderGraph
from .nodes import Unsupported, invalid_link, live_link, socket_value

MAX_GROUP_DEPTH = 32
_SKIPPED_PROPS = frozenset({"image", "image_user", "color_ramp", "node_tree", "object", "uv_map"})


class GraphBuilder:
    """One walk of one material's node tree into a :class:`ShaderGraph`.

    ``image_index(image) -> int`` turns a bpy Image (or None) into an index of
    ``SceneModel.images``; it is only called once the whole graph is known to be supported, so a
    material that falls back never loads its images. ``notes`` collects the messages met on the way.
    """

    def __init__(self, name, image_index):
        self.name = name
        self.image_index = image_index
        self.nodes = []
        self.index = {}      # (group path, node pointer) -> node index
        self.active = set()  # nodes whose inputs are being read (loop detection)
        self.images = []     # (node index, bpy Image or None), resolved after the walk
        self.notes = []

    def build(self, surface_socket):
        """The graph feeding ``surface_socket``, or None when no input on the way is linked (the
        material is constant: the caller keeps the constant reduction)."""
        surface = self.source(surface_socket, ())
        if not isinstance(surface, Link):
            return None
        if not any(isinstance(v, Link) for node in self.nodes for v in node.inputs.values()):
            return None
        for index, image in self.images:
            self.nodes[index].props["image"] = self.image_index(image)
        return ShaderGraph(self.name, self.nodes, surface)

    def note(self, text):
        if text not in self.notes:
            self.notes.append(text)

    # ------------------------------------------------------------------ sockets

    def source(self, socket, path):
        """What feeds input ``socket`` (inside the groups of ``path``): a Link, a constant, or None."""
        link = live_link(socket)
        if link is None:
            bad = invalid_link(socket)
            if bad is not None:
                self.note(f"the link from node '{bad.from_node.name}' to node '{bad.to_node.name}' is "
                          "invalid (a node loop or incompatible sockets); it is ignored, as in Cycles")
            return None
        return self.output(link.from_node, link.from_socket, path)

    def passed(self, socket, path):
        """The value of an input socket: what feeds it, else its own default value (None for a
        socket whose value Blender hides: an implicit input such as a texture's Vector or a
        shader's Normal)."""
        value = self.source(socket, path)
        if value is None and not getattr(socket, "hide_value", False):
            return socket_value(socket)
        return value

    def output(self, node, socket, path):
        """The value of output ``socket`` of ``node``."""
        kind = node.type
        if kind == "REROUTE":
            return self.passed(node.inputs[0], path) if len(node.inputs) else None
        if node.mute:
            for link in node.internal_links:
                if link.to_socket.identifier == socket.identifier:
                    return self.passed(link.from_socket, path)
            raise Unsupported(f"node '{node.name}' is muted and passes nothing to its output '{socket.name}'")
        if kind == "GROUP":
            return self.group_output(node, socket, path)
        if kind == "GROUP_INPUT":
            if not path:
                raise Unsupported(f"node '{node.name}' (GROUP_INPUT) is outside a node group")
            group = path[-1]
            outer = next((s for s in group.inputs if s.identifier == socket.identifier), None)
            return None if outer is None else self.passed(outer, path[:-1])
        entry = SUPPORTED.get(kind)
        if entry is None:
            raise Unsupported(f"node '{node.name}' ({kind}) is not supported")
        if socket.identifier not in entry[1]:
            raise Unsupported(f"output '{socket.name}' of node '{node.name}' ({kind}) is not supported")
        return Link(self.node(node, path, entry[0]), socket.identifier)

    def group_output(self, group, socket, path):
        """Inline a node group: the active Group Output's input matching ``socket``."""
        tree = group.node_tree
        if tree is None:
            raise Unsupported(f"node group '{group.name}' has no node tree")
        if len(path) >= MAX_GROUP_DEPTH:
            raise Unsupported(f"node group '{group.name}' is nested too deeply")
        outputs = [n for n in tree.nodes if n.type == "GROUP_OUTPUT"]
        if not outputs:
            raise Unsupported(f"node group '{group.name}' has no Group Output")
        out = max(outputs, key=lambda n: bool(n.is_active_output))
        inner = next((s for s in out.inputs if s.identifier == socket.identifier), None)
        return None if inner is None else self.passed(inner, path + (group,))

    # ------------------------------------------------------------------ nodes

    def node(self, node, path, supported_inputs):
        """Index of ``node`` in the graph, its inputs read first (depth first)."""
        key = (tuple(g.as_pointer() for g in path), node.as_pointer())
        found = self.index.get(key)
        if found is not None:
            return found
        if key in self.active:
            raise GraphError(f"node '{node.name}' is part of a node loop")
        self.active.add(key)
        inputs = {}
        for sock in node.inputs:
            if not sock.enabled:
                continue
            if sock.identifier not in supported_inputs:
                if live_link(sock) is not None:
                    self.note(f"input '{sock.name}' of node '{node.name}' is linked but not supported; "
                              "it is ignored")
                continue
            try:
                value = self.passed(sock, path)
            except Unsupported as exc:
                if not getattr(exc, "feeds", None):
                    exc.feeds = (sock.name, node.name)
                raise
            if value is not None:
                inputs[sock.identifier] = value
        self.active.discard(key)
        index = len(self.nodes)
        self.nodes.append(Node(node.type, inputs, self.props(node, index), node.name))
        self.index[key] = index
        return index

    def props(self, node, index):
        """The node's settings by Blender property name, plus ``image``, ``uv`` and ``ramp``."""
        props = node_settings(node)
        kind = node.type
        if kind in ("TEX_IMAGE", "TEX_ENVIRONMENT"):
            image = getattr(node, "image", None)
            props["image"] = None
            self.images.append((index, image))
            props["alpha_mode"] = image_alpha_mode(image)
        if kind in ("TEX_IMAGE", "TEX_COORD"):
            props["uv"] = "uv:"  # the render-active UV map, as Cycles' implicit UV
        elif kind in ("UVMAP", "NORMAL_MAP"):
            props["uv"] = "uv:" + str(getattr(node, "uv_map", ""))
        elif kind == "RGB":
            props["color"] = tuple(float(c) for c in node.outputs[0].default_value)
        elif kind == "VALUE":
            props["value"] = float(node.outputs[0].default_value)
        ramp = getattr(node, "color_ramp", None)
        if ramp is not None:
            props["ramp"] = {"interpolation": ramp.interpolation, "color_mode": ramp.color_mode,
                             "hue_interpolation": ramp.hue_interpolation,
                             "positions": [float(e.position) for e in ramp.elements],
                             "colors": [[float(c) for c in e.color] for e in ramp.elements]}
        return props


def image_alpha_mode(image):
    """An image's ``alpha_mode`` as Cycles applies it: Non-Color images are channel packed."""
    if image is None:
        return "STRAIGHT"
    if image.colorspace_settings.name == "Non-Color":
        return "CHANNEL_PACKED"
    return str(image.alpha_mode)


def node_settings(node):
    """The node type's own editable RNA properties (enums, booleans, numbers, strings) as plain values."""
    base = node.bl_rna.base
    shared = set(base.properties.keys()) if base is not None else set()
    props = {}
    for prop in node.bl_rna.properties:
        ident = prop.identifier
        if ident in shared or ident in _SKIPPED_PROPS or prop.is_readonly:
            continue
        if prop.type in ("POINTER", "COLLECTION"):
            continue
        value = getattr(node, ident)
        if prop.type == "ENUM" and getattr(prop, "is_enum_flag", False):
            value = sorted(value)
        elif prop.type in ("FLOAT", "INT", "BOOLEAN") and getattr(prop, "array_length", 0):
            value = tuple(value)
        props[ident] = value
    return props


# --------------------------------------------------------------------------- what a graph reads

_TEX_COORD_KEYS = {"UV": "uv:", "Generated": "generated", "Object": "object"}


def attribute_keys(graph):
    """The ``SceneModel.attributes`` keys a graph reads (UV maps, tangents, generated, object)."""
    keys = set()
    for node in graph.nodes:
        kind, props = node.type, node.props
        if kind == "TEX_IMAGE" and "Vector" not in node.inputs:
            keys.add(props.get("uv", "uv:"))
        elif kind == "UVMAP":
            keys.add(props["uv"])
        elif kind == "NORMAL_MAP":
            keys.add(props["uv"])
            keys.add("tangent:" + props["uv"][3:])
        elif kind.startswith("TEX_") and kind not in ("TEX_COORD", "TEX_ENVIRONMENT") and "Vector" not in node.inputs:
            keys.add("generated")  # procedural textures read Generated coordinates by default
        for value in node.inputs.values():
            if isinstance(value, Link) and graph.nodes[value.node].type == "TEX_COORD":
                key = _TEX_COORD_KEYS.get(value.socket)
                if key:
                    keys.add(key)
    return frozenset(keys)


# --------------------------------------------------------------------------- the constant row

_ATTRIBUTE_WIDTH = {"uv": 2, "tangent": 4}
_COLOR_INPUTS = frozenset({"Base Color", "Emission Color", "Color"})


def graph_constants(graph, images, reducers, defaults):
    """``(Materials.add keyword arguments, the evaluation's messages)`` of a graph evaluated at one
    point, each image replaced by its mean colour and each attribute by 0.5: the constant row of a
    textured material.

    The closures come from the core's walk of the closure tree (``closures.closure_leaves``, with the
    Mix / Add Shader weights); ``reducers`` maps a closure type to ``reduce(get) -> dict`` (``get(input
    name)`` -> constant), ``defaults`` completes each dict. As for the per-point rows
    (``closures.py``'s mixing rule), the row is the opaque part normalized by the opacity: colours
    (base colour, emission) are sums weighted by each closure's opaque share over the opacity, the
    other values means weighted by it, and Alpha is the opacity.
    """
    def attribute(key):
        return np.full((1, _ATTRIBUTE_WIDTH.get(key.split(":")[0], 3)), 0.5, np.float32)

    ev = Evaluation(graph, GraphInputs.single(images, attribute), image_means=True)
    rows, weights = [], []
    for index, node, weight in closure_leaves(ev):
        reduce = reducers.get(node.type)
        if reduce is None:
            raise Unsupported(f"node '{node.name}' ({node.type}) has no constant reduction")

        def get(name, index=index):
            src = graph.nodes[index].inputs.get(name)
            if src is None:
                return None
            v = np.asarray(ev.value(src, "color" if name in _COLOR_INPUTS else "float"), np.float64)
            return tuple(v[0]) if v.ndim == 2 else float(v[0])

        rows.append(dict(defaults, **reduce(get)))
        weights.append(float(weight[0]))
    # the opaque share of each closure (Transparent: none; Principled: its Alpha) and the point's
    # opacity, as closures.py's rule: the row is the opaque part normalized by the opacity
    opaque = [w * min(max(r.get("alpha", 1.0), 0.0), 1.0) for w, r in zip(weights, rows)]
    opacity = min(max(1.0 - sum(w - o for w, o in zip(weights, opaque)), 0.0), 1.0)
    if not rows or sum(opaque) <= 0:  # no opaque closure reaches the output
        return dict(defaults, base_color=(0.0, 0.0, 0.0), specular=0.0, alpha=opacity if rows else 1.0), ev.messages
    total, norm = sum(opaque), max(opacity, 1e-6)
    out = {}
    for key, first in rows[0].items():
        if isinstance(first, tuple):
            out[key] = tuple(sum(o * r[key][c] for o, r in zip(opaque, rows)) / norm for c in range(len(first)))
        else:
            out[key] = sum(o * r[key] for o, r in zip(opaque, rows)) / total
    out["alpha"] = opacity
    return out, ev.messages
