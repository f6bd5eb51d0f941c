"""Material datablocks -> rows of :class:`~ilv_engine.scene.Materials`.

The shader feeding the Material Output's Surface is reduced to the few numbers the method's BSDF
uses (``ilv_engine/materials.py``): Principled, Diffuse, Glossy (and the pre-4.0 Anisotropic),
Glass / Refraction and Emission / Background. Principled socket names are the 4.0+ ones. Anything
else (an unknown or muted shader, a linked input, no node tree, no output) falls back to the
material's viewport colour, with a message that says why; an unconnected Surface renders black,
as in Cycles.
"""
from __future__ import annotations

from .nodes import Unsupported, input_value, node_tree_in_use, surface_node
from .values import EMISSION_MAX, clamped, finite, rgb

DEFAULT_MATERIAL = "Default"
DEFAULT_COLOR = (0.8, 0.8, 0.8)


# --------------------------------------------------------------------------- shader reductions

def _principled(node):
    strength = finite(input_value(node, "Emission Strength"), 0.0)
    emission = (0.0, 0.0, 0.0)
    if strength != 0.0:
        ec = rgb(input_value(node, "Emission Color"), (0.0, 0.0, 0.0), 0.0, EMISSION_MAX)
        emission = tuple(min(max(c * strength, 0.0), EMISSION_MAX) for c in ec)
    return dict(base_color=rgb(input_value(node, "Base Color"), DEFAULT_COLOR),
                roughness=clamped(input_value(node, "Roughness"), 0.5, 0.0, 1.0),
                metallic=clamped(input_value(node, "Metallic"), 0.0, 0.0, 1.0),
                specular=clamped(input_value(node, "Specular IOR Level"), 0.5, 0.0, 1.0),
                transmission=clamped(input_value(node, "Transmission Weight"), 0.0, 0.0, 1.0),
                ior=clamped(input_value(node, "IOR"), 1.5, 1.0, 10.0),
                emission=emission)


def emitter(node):
    """An Emission or Background node as a black surface emitting colour x strength."""
    strength = clamped(input_value(node, "Strength"), 1.0, 0.0, EMISSION_MAX)
    color = rgb(input_value(node, "Color"), (1.0, 1.0, 1.0), 0.0, EMISSION_MAX)
    return dict(base_color=(0.0, 0.0, 0.0), specular=0.0,
                emission=tuple(min(c * strength, EMISSION_MAX) for c in color))


def _diffuse(node):
    return dict(base_color=rgb(input_value(node, "Color"), DEFAULT_COLOR), specular=0.0, roughness=1.0)


def _glossy(node):
    return dict(base_color=rgb(input_value(node, "Color"), DEFAULT_COLOR), metallic=1.0,
                roughness=clamped(input_value(node, "Roughness"), 0.5, 0.0, 1.0))


def _glass(node):
    return dict(base_color=rgb(input_value(node, "Color"), (1.0, 1.0, 1.0)), transmission=1.0,
                roughness=clamped(input_value(node, "Roughness"), 0.0, 0.0, 1.0),
                ior=clamped(input_value(node, "IOR"), 1.5, 1.0, 10.0))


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


def viewport_material(material):
    """The material's viewport colour as a plain diffuse surface."""
    return dict(base_color=rgb(material.diffuse_color, DEFAULT_COLOR), specular=0.0, roughness=1.0)


def reduce_material(material):
    """``(Materials.add keyword arguments, warning or None)`` for one material datablock."""
    name = material.name
    tree = node_tree_in_use(material)
    fallback = viewport_material(material)
    if tree is None:
        return fallback, f"Material '{name}' does not use nodes; using its viewport colour"
    found, node = surface_node(tree, "OUTPUT_MATERIAL")
    if not found:
        return fallback, f"Material '{name}' has no Material Output; using its viewport colour"
    if node is None:  # Cycles renders an unconnected Surface black
        return (dict(base_color=(0.0, 0.0, 0.0), specular=0.0),
                f"Material '{name}' has no Surface shader connected; rendering it black")
    reduce = _SHADERS.get(node.type)
    if reduce is None or node.mute:
        why = "a muted node" if node.mute else node.bl_label
        return fallback, f"Material '{name}': {why} is not supported; using its viewport colour"
    try:
        return reduce(node), None
    except Unsupported as exc:
        return fallback, f"Material '{name}': {exc}; using its viewport colour"


# --------------------------------------------------------------------------- the model's rows

class MaterialTable:
    """The material rows of one :class:`~ilv_engine.scene.SceneModel`: one row per material
    datablock (reduced once, its warning reported once) and each object's slot -> row map."""

    def __init__(self, model):
        self.model = model
        self.rows = {}        # original material pointer (None: no material) -> row
        self.slot_maps = {}   # (original object pointer, data pointer) -> tuple of rows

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
            values, warning = reduce_material(material)
            if warning:
                self.model.messages.append(warning)
            row = self.model.materials.add(material.name, **values)
        self.rows[key] = row
        return row
