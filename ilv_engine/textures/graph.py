"""The core description of a Blender shader node tree, and its batched evaluation at shading points.

The exporter turns a material's node tree into a :class:`ShaderGraph` (nodes with Blender's node
types, socket identifiers, property names and enum strings); :class:`Evaluation` computes the
value nodes' outputs at ``n`` shading points at once (numpy over the points, each node once:
memoized), with Cycles' implicit socket conversions:

- colour -> float: luminance, ``linear_rgb_to_gray`` with Rec.709 weights (0.2126, 0.7152, 0.0722)
- vector -> float: the mean of the three components
- float -> colour / vector: the value in every component; colour <-> vector: the same three numbers

An input absent from ``Node.inputs`` takes the node's implicit value (:data:`IMPLICIT`): the Vector
of an Image Texture is its UV map (``props["uv"]``), the Vector of a procedural texture the
Generated coordinates, every Normal input the shading normal; any other absent input its Blender
default. The value nodes themselves live in :mod:`.nodes`; closures (BSDFs, Mix/Add Shader) and the
normal-perturbing nodes register their sockets here with :func:`register` (from ``closures.py``).
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import nodes as _nodes

#: Cycles' ``linear_rgb_to_gray`` weights for Blender's default scene-linear space (Rec.709).
LUMINANCE = np.array([0.2126, 0.7152, 0.0722], np.float32)

KINDS = ("float", "color", "vector")


class GraphError(ValueError):
    """A graph that cannot be built or evaluated (a node loop, a dangling link, an unknown node)."""


@dataclass(frozen=True)
class Link:
    """The output ``socket`` (Blender's ``socket.identifier``) of ``ShaderGraph.nodes[node]``."""
    node: int
    socket: str


@dataclass
class Node:
    """One node: Blender's ``node.type``, its enabled inputs (identifier -> constant or
    :class:`Link`; absent = unlinked and implicit), its settings, and its name (for messages)."""
    type: str
    inputs: dict = field(default_factory=dict)
    props: dict = field(default_factory=dict)
    name: str = ""

    def label(self) -> str:
        return f"node '{self.name or self.type}' ({self.type})"


#: node type -> (input identifiers, output identifiers) the core understands. Value nodes are
#: listed here; closures.py adds its rows with :func:`register`. Props each value node reads
#: (beyond Blender's own names listed in the spec): RGB ``props["color"]`` (its output's
#: default_value, rgba), VALUE ``props["value"]``, TEX_IMAGE ``props["alpha_mode"]``
#: (Image.alpha_mode; "CHANNEL_PACKED" also for Non-Color images, as Cycles treats them).
SUPPORTED: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "TEX_IMAGE": (("Vector",), ("Color", "Alpha")),
    "TEX_COORD": ((), ("Generated", "Normal", "UV", "Object", "Camera", "Window", "Reflection")),
    "UVMAP": ((), ("UV",)),
    "MAPPING": (("Vector", "Location", "Rotation", "Scale"), ("Vector",)),
    "MIX": (("Factor_Float", "Factor_Vector", "A_Float", "B_Float", "A_Vector", "B_Vector",
             "A_Color", "B_Color"), ("Result_Float", "Result_Vector", "Result_Color")),
    "MIX_RGB": (("Fac", "Color1", "Color2"), ("Color",)),
    "VALTORGB": (("Fac",), ("Color", "Alpha")),
    "MATH": (("Value", "Value_001", "Value_002"), ("Value",)),
    "INVERT": (("Fac", "Color"), ("Color",)),
    "GAMMA": (("Color", "Gamma"), ("Color",)),
    "HUE_SAT": (("Hue", "Saturation", "Value", "Fac", "Color"), ("Color",)),
    "SEPARATE_COLOR": (("Color",), ("Red", "Green", "Blue")),
    "COMBINE_COLOR": (("Red", "Green", "Blue"), ("Color",)),
    "SEPXYZ": (("Vector",), ("X", "Y", "Z")),
    "COMBXYZ": (("X", "Y", "Z"), ("Vector",)),
    "RGB": ((), ("Color",)),
    "VALUE": ((), ("Value",)),
    "TEX_CHECKER": (("Vector", "Color1", "Color2", "Scale"), ("Color", "Fac")),
    "FRESNEL": (("IOR", "Normal"), ("Fac",)),
    "LAYER_WEIGHT": (("Blend", "Normal"), ("Fresnel", "Facing")),
}

#: node type -> evaluator(ev, index, node) -> {output identifier: (kind, array or zero-argument
#: callable giving it)}: the value nodes of :mod:`.nodes` and whatever :func:`register` adds.
EVALUATORS: dict[str, Callable] = dict(_nodes.NODES)

#: (node type or "*", input identifier) -> the implicit source of an absent input:
#: "uv" (the node's ``props["uv"]`` attribute), "generated", or "normal" (inputs.ns).
IMPLICIT = {("TEX_IMAGE", "Vector"): "uv", ("TEX_CHECKER", "Vector"): "generated",
            ("*", "Normal"): "normal"}


def register(node_type, inputs, outputs, evaluate=None):
    """Add (or replace) a node type's socket lists in :data:`SUPPORTED` (closures.py registers
    BSDF_*, EMISSION, MIX_SHADER, ADD_SHADER, NORMAL_MAP, BUMP). ``evaluate``, when given, makes
    the node's outputs values the :class:`Evaluation` computes (NORMAL_MAP / BUMP "Normal"): a
    function ``(ev, index, node) -> {identifier: (kind, array)}`` as the value nodes'."""
    SUPPORTED[node_type] = (tuple(inputs), tuple(outputs))
    if evaluate is not None:
        EVALUATORS[node_type] = evaluate


def _canonical(value):
    """A JSON-able form of a constant, prop or link, equal for equal values."""
    if isinstance(value, Link):
        return {"link": [int(value.node), str(value.socket)]}
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_canonical(v) for v in (value.tolist() if isinstance(value, np.ndarray) else value)]
    if isinstance(value, (bool, np.bool_)) or value is None or isinstance(value, str):
        return value if not isinstance(value, np.bool_) else bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return repr(value)


@dataclass
class ShaderGraph:
    """A material's node graph: its nodes and the closure linked to the Material Output's Surface.
    Construction validates it: every link points at an existing node (and, for a known type, at
    one of its outputs); a loop raises :class:`GraphError` naming a node in it."""
    name: str
    nodes: list
    surface: Link | None = None

    def __post_init__(self):
        count = len(self.nodes)
        links = []
        for index, node in enumerate(self.nodes):
            for ident, source in node.inputs.items():
                known = SUPPORTED.get(node.type)
                if known is not None and ident not in known[0]:
                    raise GraphError(f"Material '{self.name}': {node.label()} has no input '{ident}'")
                if isinstance(source, Link):
                    self._check_link(source, f"input '{ident}' of {node.label()}")
                    links.append((index, source.node))
        if self.surface is not None:
            self._check_link(self.surface, "the Surface output")
        self._check_acyclic(links, count)

    def _check_link(self, link, where):
        if not (0 <= link.node < len(self.nodes)):
            raise GraphError(f"Material '{self.name}': {where} links to node {link.node}, "
                             f"which the graph lacks ({len(self.nodes)} nodes)")
        target = self.nodes[link.node]
        known = SUPPORTED.get(target.type)
        if known is not None and link.socket not in known[1]:
            raise GraphError(f"Material '{self.name}': {where} links to '{link.socket}', "
                             f"which {target.label()} does not output")

    def _check_acyclic(self, links, count):
        """Depth-first search over the links (iterative: deep graphs never hit recursion limits)."""
        feeds = [[] for _ in range(count)]
        for consumer, producer in links:
            feeds[consumer].append(producer)
        state = [0] * count  # 0 unseen, 1 on the current path, 2 done
        for start in range(count):
            if state[start]:
                continue
            stack = [(start, iter(feeds[start]))]
            state[start] = 1
            while stack:
                index, pending = stack[-1]
                step = next(pending, None)
                if step is None:
                    state[index] = 2
                    stack.pop()
                elif state[step] == 1:
                    raise GraphError(f"Material '{self.name}': {self.nodes[step].label()} "
                                     "is part of a node loop")
                elif state[step] == 0:
                    state[step] = 1
                    stack.append((step, iter(feeds[step])))

    def digest(self) -> str:
        """A hash of what the graph computes: node types, inputs (constants and links), props and
        the surface link. Names are left out (they change no value), and so are the images'
        pixels (``props["image"]`` is an index; the scene fingerprints images separately)."""
        body = {"nodes": [[n.type, _canonical(n.inputs), _canonical(n.props)] for n in self.nodes],
                "surface": _canonical(self.surface)}
        text = json.dumps(body, sort_keys=True, separators=(",", ":"))
        return hashlib.blake2b(text.encode("utf-8"), digest_size=16).hexdigest()


@dataclass
class GraphInputs:
    """What a graph may read at n shading points. ``attribute(key)`` gives an interpolated
    per-corner attribute ((n, C) float32) or None when the mesh lacks it. ``backfacing`` ((n,)
    bool, optional; None = every point seen from the front of its surface) is Cycles'
    SD_BACKFACING, which inverts the IOR of Fresnel and Layer Weight."""
    p: np.ndarray
    ns: np.ndarray
    ng: np.ndarray
    wo: np.ndarray
    attribute: Callable
    images: list
    backfacing: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(len(self.p))

    @staticmethod
    def single(images, attribute=None):
        """One point facing +Z (for a graph's constant stand-in, see ``Evaluation(image_means=)``)."""
        up = np.array([[0.0, 0.0, 1.0]], np.float32)
        return GraphInputs(p=np.zeros((1, 3), np.float32), ns=up, ng=up, wo=up,
                           attribute=attribute or (lambda key: None), images=list(images))


class Evaluation:
    """One evaluation of a graph at one batch of points; memoizes node outputs and attributes.
    ``image_means=True`` replaces every image lookup by the image's mean colour (the constant
    row a material with a graph keeps). ``messages`` holds each warning once."""

    def __init__(self, graph: ShaderGraph, inputs: GraphInputs, *, image_means: bool = False):
        self.graph = graph
        self.inputs = inputs
        self.n = inputs.n
        self.image_means = image_means
        self.messages: list[str] = []
        self._outputs: dict[int, dict] = {}
        self._attributes: dict[str, np.ndarray | None] = {}
        self._linked = {(s.node, s.socket) for node in graph.nodes for s in node.inputs.values()
                        if isinstance(s, Link)}

    # ---- messages, attributes ---------------------------------------------------------------
    def note(self, index, text):
        """Record a warning about node ``index`` (once)."""
        node = self.graph.nodes[index] if index is not None else None
        line = f"Material '{self.graph.name}': " + (f"{node.label()}: " if node else "") + text
        if line not in self.messages:
            self.messages.append(line)

    def attribute(self, index, key, channels):
        """The (n, channels) float32 attribute ``key``; zeros and a message when absent."""
        if key not in self._attributes:
            data = self.inputs.attribute(key) if key else None
            self._attributes[key] = None if data is None else np.asarray(data, np.float32)
        data = self._attributes[key]
        if data is None or data.shape[0] != self.n:
            self.note(index, f"reads attribute '{key}' that the mesh lacks; using zeros" if key
                      else "names no UV map; using zeros")
            return np.zeros((self.n, channels), np.float32)
        if data.shape[1] >= channels:
            return data[:, :channels]
        return np.concatenate([data, np.zeros((self.n, channels - data.shape[1]), np.float32)], 1)

    def is_linked(self, index, socket) -> bool:
        """Whether some node input reads output ``socket`` of node ``index``."""
        return (index, socket) in self._linked

    # ---- values -----------------------------------------------------------------------------
    def output(self, index, socket):
        """(kind, array) of output ``socket`` of node ``index`` (computed once)."""
        outs = self._outputs.get(index)
        if outs is None:
            node = self.graph.nodes[index]
            evaluate = EVALUATORS.get(node.type)
            if evaluate is None:
                closure = node.type in SUPPORTED
                raise GraphError(f"Material '{self.graph.name}': {node.label()} "
                                 + ("is a closure, not a value" if closure else "is not supported"))
            with np.errstate(all="ignore"):
                outs = self._outputs[index] = dict(evaluate(self, index, node))
        entry = outs.get(socket)
        if entry is None:
            raise GraphError(f"Material '{self.graph.name}': {self.graph.nodes[index].label()} "
                             f"has no output '{socket}'")
        kind, data = entry
        if callable(data):
            with np.errstate(all="ignore"):
                data = np.asarray(data(), np.float32)
            outs[socket] = (kind, data)
        return kind, data

    def value(self, source, kind) -> np.ndarray:
        """``source`` (a :class:`Link`, a constant float / tuple, or None = zeros) as ``kind``:
        "float" -> (n,), "color" / "vector" -> (n, 3) float32, with Blender's implicit conversions.
        A constant tuple of 4 is a colour (rgba), of 3 a vector."""
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, not {kind!r}")
        if isinstance(source, Link):
            have, data = self.output(source.node, source.socket)
        elif source is None:
            return np.zeros((self.n,) if kind == "float" else (self.n, 3), np.float32)
        else:
            const = np.asarray(source, np.float32).reshape(-1)
            have = "float" if const.size == 1 else ("color" if const.size == 4 else "vector")
            data = np.broadcast_to(const[:1] if have == "float" else const[:3],
                                   (self.n, 1 if have == "float" else 3))
            data = data[:, 0] if have == "float" else data
        return convert(data, have, kind)

    def input(self, node_index, identifier, kind, default=None):
        """The value of input ``identifier`` of node ``node_index`` as ``kind``: its link or
        constant, else its implicit value (:data:`IMPLICIT`), else ``default``."""
        node = self.graph.nodes[node_index]
        if identifier in node.inputs:
            return self.value(node.inputs[identifier], kind)
        implicit = IMPLICIT.get((node.type, identifier)) or IMPLICIT.get(("*", identifier))
        if implicit == "normal":
            return convert(np.asarray(self.inputs.ns, np.float32), "vector", kind)
        if implicit == "uv":
            return convert(self.attribute(node_index, node.props.get("uv"), 3), "vector", kind)
        if implicit == "generated":
            return convert(self.attribute(node_index, "generated", 3), "vector", kind)
        return self.value(default, kind)


def convert(data, have, want):
    """Cycles' implicit conversion of a socket value from kind ``have`` to kind ``want``."""
    data = np.asarray(data, np.float32)
    if have == want or (have != "float" and want != "float"):
        return data
    if want == "float":
        return data @ LUMINANCE if have == "color" else data.mean(axis=1, dtype=np.float32)
    return np.repeat(data[:, None], 3, axis=1)
