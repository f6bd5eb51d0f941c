"""Material datablocks -> rows of :class:`~ilv_engine.scene.Materials`.

A Surface closure tree with a linked input on the way (a texture, a math node, a Mix Shader of
two BSDFs) becomes a :class:`~ilv_engine.textures.graph.ShaderGraph` (``SceneModel.material_graphs``,
built by :mod:`.graphs`) when every node on the way is supported, plus a constant row: the graph at
one point with each image replaced by its mean colour. A constant tree is reduced to the few numbers
the method's BSDF uses (``ilv_engine/materials.py``): Principled, Diffuse, Glossy (and the pre-4.0
Anisotropic), Glass / Refraction and Emission / Background. Principled socket names are the 4.0+
ones. Anything else (an unsupported or muted node, no node tree, no output) falls back to the
material's viewport colour with one message that names the node; an unconnected Surface renders
black, as in Cycles. A linked Volume or Displacement on the Material Output is not rendered
(:func:`unrendered_outputs`; :class:`MaterialTable` names it in the export's left-out messages); a
material with a Volume shader and no Surface is left transparent, the surface Cycles renders around
a volume.
"""
from __future__ import annotations

from ...textures.graph import GraphError
from .graphs import GraphBuilder, attribute_keys, graph_constants
from .images import ImageCache
from .nodes import Unsupported, input_value, is_linked, linked_node, node_tree_in_use, output_node
from .values import EMISSION_MAX, clamped, finite, rgb

DEFAULT_MATERIAL = "Default"
DEFAULT_COLOR = (0.8, 0.8, 0.8)
TRANSPARENT = dict(base_color=(0.0, 0.0, 0.0), specular=0.0, alpha=0.0)  # a Transparent BSDF of white


# --------------------------------------------------------------------------- shader reductions
# Each reduction reads a shader's inputs through ``get(input name) -> constant or None`` (None: the
# input is absent; the reduction's default applies): from a bpy node (:func:`node_getter`) for a
# constant material, from a graph evaluated at one point for the constant row of a textured one.

def _principled(get):
    strength = finite(get("Emission Strength"), 0.0)
    emission = (0.0, 0.0, 0.0)
    if strength != 0.0:
        ec = rgb(get("Emission Color"), (0.0, 0.0, 0.0), 0.0, EMISSION_MAX)
        emission = tuple(min(max(c * strength, 0.0), EMISSION_MAX) for c in ec)
    return dict(base_color=rgb(get("Base Color"), DEFAULT_COLOR),
                roughness=clamped(get("Roughness"), 0.5, 0.0, 1.0),
                metallic=clamped(get("Metallic"), 0.0, 0.0, 1.0),
                specular=clamped(get("Specular IOR Level"), 0.5, 0.0, 1.0),
                transmission=clamped(get("Transmission Weight"), 0.0, 0.0, 1.0),
                ior=clamped(get("IOR"), 1.5, 1.0, 10.0),
                emission=emission,
                alpha=clamped(get("Alpha"), 1.0, 0.0, 1.0))


def emitter(get):
    """An Emission or Background node as a black surface emitting colour x strength."""
    strength = clamped(get("Strength"), 1.0, 0.0, EMISSION_MAX)
    color = rgb(get("Color"), (1.0, 1.0, 1.0), 0.0, EMISSION_MAX)
    return dict(base_color=(0.0, 0.0, 0.0), specular=0.0,
                emission=tuple(min(c * strength, EMISSION_MAX) for c in color))


def _diffuse(get):
    return dict(base_color=rgb(get("Color"), DEFAULT_COLOR), specular=0.0, roughness=1.0)


def _glossy(get):
    return dict(base_color=rgb(get("Color"), DEFAULT_COLOR), metallic=1.0,
                roughness=clamped(get("Roughness"), 0.5, 0.0, 1.0))


def _glass(get):
    return dict(base_color=rgb(get("Color"), (1.0, 1.0, 1.0)), transmission=1.0,
                roughness=clamped(get("Roughness"), 0.0, 0.0, 1.0),
                ior=clamped(get("IOR"), 1.5, 1.0, 10.0))


def _transparent(get):
    return dict(TRANSPARENT)


_SHADERS = {
    "BSDF_PRINCIPLED": _principled,
    "BSDF_DIFFUSE": _diffuse,
    "BSDF_GLOSSY": _glossy,
    "BSDF_ANISOTROPIC": _glossy,  # before 4.0 a node of its own, since then the Glossy BSDF
    "BSDF_GLASS": _glass,
    "BSDF_REFRACTION": _glass,
    "EMISSION": emitter,
    "BACKGROUND": emitter,
}
# closures that only a graph's constant row meets (a constant material with them falls back)
_GRAPH_SHADERS = dict(_SHADERS, BSDF_TRANSPARENT=_transparent)
_ROW_DEFAULTS = dict(base_color=DEFAULT_COLOR, emission=(0.0, 0.0, 0.0), roughness=0.5, metallic=0.0,
                     specular=0.5, transmission=0.0, ior=1.5, alpha=1.0)


def node_getter(node):
    """``get(name)`` of a bpy node's unlinked inputs (:class:`Unsupported` for a missing or linked one)."""
    return lambda name: input_value(node, name)


def viewport_material(material):
    """The material's viewport colour as a plain diffuse surface."""
    return dict(base_color=rgb(material.diffuse_color, DEFAULT_COLOR), specular=0.0, roughness=1.0)


def unrendered_outputs(material):
    """The inputs of a material's Material Output besides Surface that are linked and that the
    engine does not render: a tuple of "Volume" and / or "Displacement"."""
    tree = node_tree_in_use(material)
    out = output_node(tree, "OUTPUT_MATERIAL") if tree is not None else None
    if out is None:
        return ()
    return tuple(name for name in ("Volume", "Displacement")
                 if out.inputs.get(name) is not None and linked_node(out.inputs[name]) is not None)


def reduce_material(material, images=None):
    """``(Materials.add keyword arguments, ShaderGraph or None, messages)`` for one material datablock.

    A Surface tree with a linked input on the way becomes a :class:`ShaderGraph` (when every node
    on the way is supported) whose constant row comes from :func:`.graphs.graph_constants`; a
    constant tree is reduced as before. ``images``: the export's :class:`~.images.ImageCache`
    (None: no graphs, every material reduced to constants)."""
    name = material.name
    tree = node_tree_in_use(material)
    fallback = viewport_material(material)
    if tree is None:
        return fallback, None, [f"Material '{name}' does not use nodes; using its viewport colour"]
    out = output_node(tree, "OUTPUT_MATERIAL")
    if out is None:
        return fallback, None, [f"Material '{name}' has no Material Output; using its viewport colour"]
    surface = out.inputs.get("Surface")
    node = linked_node(surface) if surface is not None else None
    if node is None:
        if "Volume" in unrendered_outputs(material):  # a volume's boundary: Cycles lets light through
            return dict(TRANSPARENT), None, []
        # Cycles renders an unconnected Surface black
        return (dict(base_color=(0.0, 0.0, 0.0), specular=0.0), None,
                [f"Material '{name}' has no Surface shader connected; rendering it black"])
    notes = []
    constant = node.type in _SHADERS and not node.mute and not any(
        s.enabled and is_linked(s) for s in node.inputs)
    if images is not None and not constant:
        decided, values, graph, notes = _graph_material(material, surface, images)
        if decided:
            return (fallback if values is None else values), graph, notes
    reduce = _SHADERS.get(node.type)
    if reduce is None or node.mute:
        why = "a muted node" if node.mute else node.bl_label
        return fallback, None, notes + [f"Material '{name}': {why} is not supported; using its viewport colour"]
    try:
        return reduce(node_getter(node)), None, notes
    except Unsupported as exc:
        return fallback, None, notes + [f"Material '{name}': {exc}; using its viewport colour"]


def _graph_material(material, surface, images):
    """``(decided, constant row or None, graph or None, messages)``. Not decided: the tree is
    constant and the caller reduces it; decided with no row: the viewport-colour fallback."""
    name = material.name
    builder = GraphBuilder(name, lambda image: images.index_of(image, f"Material '{name}': Image Texture"))
    try:
        graph = builder.build(surface)
    except Unsupported as exc:
        feeds = getattr(exc, "feeds", None)
        where = f" (it feeds '{feeds[0]}' of node '{feeds[1]}')" if feeds else ""
        return True, None, None, [f"Material '{name}': {exc}{where}; using its viewport colour"]
    except GraphError as exc:
        return True, None, None, [f"Material '{name}': {exc}; using its viewport colour"]
    except Exception as exc:  # an odd node or socket: one message, never a traceback
        return True, None, None, [f"Material '{name}': its node tree cannot be read "
                                  f"({type(exc).__name__}: {exc}); using its viewport colour"]
    notes = [f"Material '{name}': {note}" for note in builder.notes]
    if graph is None:
        return False, None, None, notes
    try:
        values, messages = graph_constants(graph, images.model.images, _GRAPH_SHADERS, _ROW_DEFAULTS)
    except (Unsupported, GraphError) as exc:
        return True, None, None, notes + [f"Material '{name}': {exc}; using its viewport colour"]
    except Exception as exc:
        return True, None, None, notes + [f"Material '{name}': its graph cannot be evaluated "
                                          f"({type(exc).__name__}: {exc}); using its viewport colour"]
    return True, values, graph, notes + [m for m in messages if m not in notes]


# --------------------------------------------------------------------------- the model's rows

class MaterialTable:
    """The material rows of one :class:`~ilv_engine.scene.SceneModel`: one row per material
    datablock (reduced once, its warning reported once) and each object's slot -> row map.
    ``left_out``: the export's :class:`~ilv_engine.blender.export.LeftOut` (``add(kind, name)``),
    told of each material's :func:`unrendered_outputs`."""

    def __init__(self, model, left_out, kept_images=None):
        self.model = model
        self.left_out = left_out
        self.images = ImageCache(model, kept_images)
        self.rows = {}        # original material pointer (None: no material) -> row
        self.slot_maps = {}   # (original object pointer, data pointer) -> tuple of rows
        self.keys = {}        # row -> attribute keys its graph reads (rows with a graph only)

    def slot_map(self, obj):
        """Material row of each of an evaluated object's slots (the default row when it has none)."""
        key = (obj.original.as_pointer(), obj.data.as_pointer() if obj.data is not None else 0)
        cached = self.slot_maps.get(key)
        if cached is None:
            rows = tuple(self.row(slot.material) for slot in obj.material_slots)
            cached = self.slot_maps[key] = rows or (self.row(None),)
        return cached

    def row(self, material):
        """The row of a material datablock (None: the default material), added on first use."""
        key = None if material is None else material.original.as_pointer()
        row = self.rows.get(key)
        if row is not None:
            return row
        if material is None:
            row = self.model.materials.add(DEFAULT_MATERIAL, base_color=DEFAULT_COLOR, specular=0.0,
                                           roughness=1.0)
        else:
            values, graph, messages = reduce_material(material, self.images)
            self.model.messages.extend(messages)
            for socket in unrendered_outputs(material):
                self.left_out.add(socket, material.name)
            row = self.model.materials.add(material.name, **values)
            if graph is not None:
                self.model.material_graphs[row] = graph
                self.keys[row] = attribute_keys(graph)
        self.rows[key] = row
        return row

    def attribute_keys(self, rows):
        """The attribute keys the graphs of material ``rows`` read (a sorted tuple)."""
        return tuple(sorted(set().union(*(self.keys.get(r, ()) for r in rows))))
