"""The closure tree of a :class:`~.graph.ShaderGraph` at n points: one per-point BSDF row each
(a ``materials.MaterialTable`` of n rows) and the shading normal the BSDFs' Normal inputs give.

Closures (Blender's node types; the socket identifiers are Blender 4.2-5.0's, registered in
``graph.SUPPORTED`` below):

* ``BSDF_PRINCIPLED``: Base Color, Roughness, Metallic, Specular IOR Level, IOR, Transmission
  Weight, Alpha, Emission Color x Emission Strength, Normal, reduced as a constant material is
  (``MaterialTable.from_principled``); Alpha < 1 is Cycles' mix of a Transparent BSDF (weight
  1 - Alpha) and the opaque rest. Coat, sheen, subsurface, anisotropy and thin film are not modelled.
* ``BSDF_DIFFUSE``: Lambert with albedo Color (Oren-Nayar Roughness is not modelled).
* ``BSDF_GLOSSY``: the GGX lobe with F0 = Color, alpha = Roughness^2 (Schlick's Fresnel toward
  white, as the reduced Principled metal; every distribution is GGX); a mirror below
  ``MIRROR_ROUGHNESS``.
* ``BSDF_GLASS`` / ``BSDF_REFRACTION``: smooth glass of IOR, each refraction tinted by Color
  (Cycles tints every event of these BSDFs; Refraction's missing reflection is not modelled).
* ``BSDF_TRANSPARENT``: the alpha test's transparency, weighted by the luminance of Color.
* ``EMISSION``: radiance Color x Strength. ``MIX_SHADER`` (Fac), ``ADD_SHADER``.

**Mixing rule** (the table holds one reduced BSDF per point, so a mix of closures is reduced to
one): every closure reached through Mix / Add Shader has a weight w (products of 1 - Fac / Fac
along the way; Add: 1 each). The transparent weight T is the sum of w x (1 - Alpha) of Principled
closures and w x lum(Color) of Transparent ones; the point's opacity is 1 - T (clamped to [0, 1]),
the probability that the alpha test keeps a hit. The row is the opaque part normalized by the
opacity (a kept hit shades at full weight, so the stochastic alpha test stays unbiased): Lambert
``kd``, GGX ``f0`` and ``emission`` are the weighted sums of the closures' / opacity (linear in the
mix factors); the GGX alpha is the mean of the closures' alphas weighted by w x lum(f0) (their
lobes' strength); the point is glass (mirror) where the glass (mirror) closures' normalized
weight exceeds 0.5, with their weighted mean IOR and tint. The shading normal is the w-weighted
mean of the BSDFs' Normal inputs, normalized and kept on the geometric normal's side.

Normal inputs: ``NORMAL_MAP`` (tangent space; Cycles' ``svm_node_normal_map``: colour decoded as
2c - 1, N = normalize(c.x T + c.y sign (N x T) + c.z N) with the interpolated, unnormalized tangent
T and bitangent sign of the attribute ``tangent:<uv map>`` and the interpolated corner normal,
flipped for a back face, then Strength: normalize(ns + (N - ns) x Strength); without a tangent
attribute the shading normal, with one message) and ``BUMP`` (below).
"""
from __future__ import annotations

import numpy as np

from ..materials import MIRROR_ROUGHNESS, MaterialTable
from . import graph as _graph
from .graph import LUMINANCE, Evaluation, GraphError, Link

#: a Bump node's height is differentiated over this fraction of the scene's bounding-box diagonal
#: times its Filter Width (Cycles offsets by Filter Width x the pixel footprint, from ray
#: differentials the core does not carry: 1e-3 of the diagonal is about one pixel of a 1000-pixel
#: view of the whole scene). See ``shading.SurfaceInputs.offsets``.
BUMP_FOOTPRINT = 1e-3
MAX_CLOSURES = 256  # closure leaves a Surface may unfold into (Mix / Add Shader trees)

# Blender's socket defaults of the inputs modelled (an input absent from ``Node.inputs``)
_WHITE = (1.0, 1.0, 1.0, 1.0)
_GREY = (0.8, 0.8, 0.8, 1.0)

# the closures' input / output identifiers (Blender 4.2-5.0, checked in the bpy 5.0 wheel); a
# constant of an input not modelled is harmless, so every identifier Blender has is listed
_CLOSURES = {
    "BSDF_PRINCIPLED": (("Base Color", "Metallic", "Roughness", "IOR", "Alpha", "Normal", "Weight",
                         "Diffuse Roughness", "Subsurface Weight", "Subsurface Radius", "Subsurface Scale",
                         "Subsurface IOR", "Subsurface Anisotropy", "Specular IOR Level", "Specular Tint",
                         "Anisotropic", "Anisotropic Rotation", "Tangent", "Transmission Weight", "Coat Weight",
                         "Coat Roughness", "Coat IOR", "Coat Tint", "Coat Normal", "Sheen Weight",
                         "Sheen Roughness", "Sheen Tint", "Emission Color", "Emission Strength",
                         "Thin Film Thickness", "Thin Film IOR"), ("BSDF",)),
    "BSDF_DIFFUSE": (("Color", "Roughness", "Normal", "Weight"), ("BSDF",)),
    "BSDF_GLOSSY": (("Color", "Roughness", "Anisotropy", "Rotation", "Normal", "Tangent", "Weight"), ("BSDF",)),
    "BSDF_GLASS": (("Color", "Roughness", "IOR", "Normal", "Weight", "Thin Film Thickness", "Thin Film IOR"),
                   ("BSDF",)),
    "BSDF_REFRACTION": (("Color", "Roughness", "IOR", "Normal", "Weight"), ("BSDF",)),
    "BSDF_TRANSPARENT": (("Color", "Weight"), ("BSDF",)),
    "EMISSION": (("Color", "Strength", "Weight"), ("Emission",)),
    "MIX_SHADER": (("Fac", "Shader", "Shader_001"), ("Shader",)),
    "ADD_SHADER": (("Shader", "Shader_001"), ("Shader",)),
}


def _unit(v, fallback):
    """Rows of ``v`` normalized; ``fallback``'s rows where ``v`` is zero or not finite."""
    length = np.sqrt(np.einsum("ij,ij->i", v, v))
    ok = np.isfinite(length) & (length > 1e-12)
    return np.where(ok[:, None], v / np.where(ok, length, 1.0)[:, None], fallback).astype(np.float32)


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def facing(n, ng, min_cos=0.01):
    """Normals ``n`` kept on the side of the geometric normals ``ng`` (at least ``min_cos`` from
    the tangent plane: a bent normal past the surface is pulled back along ``ng``)."""
    c = _dot(n, ng)
    return _unit(n + np.maximum(min_cos - c, 0.0)[:, None] * ng, ng)


# -- the normal-perturbing nodes (values of the graph: registered as its evaluators) -------------
def _normal_map(ev: Evaluation, index, node):
    """NORMAL_MAP's "Normal" (tangent space), Cycles' formula (module docstring)."""
    inputs = ev.inputs
    ns = np.asarray(inputs.ns, np.float32)
    space = node.props.get("space", "TANGENT")
    if space != "TANGENT":
        ev.note(index, f"space {space} is not supported (tangent space only); using the shading normal")
        return {"Normal": ("vector", ns)}
    uv = node.props.get("uv") or ""
    key = node.props.get("tangent") or ("tangent:" + uv[3:] if uv.startswith("uv:") else "")
    tangent = inputs.attribute(key) if key else None
    if tangent is None or np.shape(tangent) != (ev.n, 4):
        ev.note(index, f"the mesh has no tangents for UV map '{uv[3:] or '(active)'}'; using the shading normal")
        return {"Normal": ("vector", ns)}
    tangent = np.asarray(tangent, np.float32)
    color = 2.0 * ev.input(index, "Color", "color", (0.5, 0.5, 1.0, 1.0)) - 1.0
    strength = np.maximum(ev.input(index, "Strength", "float", 1.0), 0.0)
    normal = getattr(inputs, "normal_raw", None)
    backfacing = inputs.backfacing
    if normal is None:  # plain GraphInputs: the facing shading normal stands for the stored one
        normal, backfacing = ns, None
    t = tangent[:, :3]
    b = tangent[:, 3:4] * np.cross(normal, t)
    n = _unit(color[:, :1] * t + color[:, 1:2] * b + color[:, 2:3] * normal, ns)
    if backfacing is not None:
        n = np.where(np.asarray(backfacing)[:, None], -n, n)
    n = _unit(ns + (n - ns) * strength[:, None], ns)
    return {"Normal": ("vector", n)}


def _bump(ev: Evaluation, index, node):
    """BUMP's "Normal": Mikkelsen's surface gradient of the Height, as Cycles' ``svm_node_set_bump``.

    The height is evaluated at the point and at two points offset along the surface (``dx``, ``dy``:
    ``inputs.offsets``, BUMP_FOOTPRINT x Filter Width x the scene's diagonal apart); with
    R_x = dy x N, R_y = N x dx, det = dx . R_x and g = (h_x - h) R_x + (h_y - h) R_y,
    N' = normalize(|det| N - Distance sign(det) g) (Distance negated by Invert), then
    normalize(Strength N' + (1 - Strength) N).
    """
    inputs = ev.inputs
    ns = np.asarray(inputs.ns, np.float32)
    normal_in = node.inputs.get("Normal")
    n_in = _unit(ev.value(normal_in, "vector"), ns) if isinstance(normal_in, Link) else ns
    offsets = getattr(inputs, "offsets", None)
    if not isinstance(node.inputs.get("Height"), Link) or offsets is None:
        return {"Normal": ("vector", n_in)}  # a constant height (or no surface to step on) bends nothing
    width = np.clip(np.nan_to_num(ev.input(index, "Filter Width", "float", 0.1), nan=0.1), 0.01, 10.0)
    in_x, in_y, dx, dy = offsets(width * BUMP_FOOTPRINT)
    h = ev.input(index, "Height", "float", 1.0)
    heights = []
    for shifted in (in_x, in_y):
        other = Evaluation(ev.graph, shifted, image_means=ev.image_means)
        heights.append(other.input(index, "Height", "float", 1.0))
        for line in other.messages:
            if line not in ev.messages:
                ev.messages.append(line)
    distance = ev.input(index, "Distance", "float", 0.001) * (-1.0 if node.props.get("invert") else 1.0)
    strength = np.maximum(ev.input(index, "Strength", "float", 1.0), 0.0)
    rx, ry = np.cross(dy, n_in), np.cross(n_in, dx)
    det = _dot(dx, rx)
    grad = (heights[0] - h)[:, None] * rx + (heights[1] - h)[:, None] * ry
    n_out = _unit(np.abs(det)[:, None] * n_in - (distance * np.sign(det))[:, None] * grad, n_in)
    return {"Normal": ("vector", _unit(strength[:, None] * n_out + (1.0 - strength)[:, None] * n_in, n_in))}


# -- the closure tree ----------------------------------------------------------------------------
def _leaves(ev: Evaluation, link, weight, out, depth=0):
    """Append (node index, node, weight (n,)) of every closure leaf under ``link`` to ``out``."""
    if depth > 256 or len(out) > MAX_CLOSURES:  # a DAG of shared Mix Shaders can unfold exponentially
        raise GraphError(f"Material '{ev.graph.name}': the closure tree unfolds into more than "
                         f"{MAX_CLOSURES} closures (or 256 levels)")
    if not isinstance(link, Link):
        return  # an unlinked shader socket: no closure (black, as Cycles)
    node = ev.graph.nodes[link.node]
    if node.type == "MIX_SHADER":
        fac = np.clip(np.nan_to_num(ev.input(link.node, "Fac", "float", 0.5), nan=0.5), 0.0, 1.0)
        _leaves(ev, node.inputs.get("Shader"), weight * (1.0 - fac), out, depth + 1)
        _leaves(ev, node.inputs.get("Shader_001"), weight * fac, out, depth + 1)
    elif node.type == "ADD_SHADER":
        _leaves(ev, node.inputs.get("Shader"), weight, out, depth + 1)
        _leaves(ev, node.inputs.get("Shader_001"), weight, out, depth + 1)
    elif node.type in _CLOSURES:
        out.append((link.node, node, weight))
    else:
        raise GraphError(f"Material '{ev.graph.name}': {node.label()} is not a closure "
                         "(the Surface needs a shader)")


def closure_leaves(ev: Evaluation):
    """The closures the Surface mixes: ``[(node index, node, weight (n,))]``, the weights the products
    of Mix Shader factors along the way (Add Shader: 1 each); the one walk of the closure tree
    (the exporter's constant rows go through it too)."""
    leaves = []
    _leaves(ev, ev.graph.surface, np.ones(ev.n, np.float32), leaves)
    return leaves


def _principled_alpha(ev, i):
    return np.clip(np.nan_to_num(ev.input(i, "Alpha", "float", 1.0), nan=1.0), 0.0, 1.0)


def _transparency(ev, i, node):
    """(n,) the share of closure leaf ``i`` that the alpha test lets through (of its weight)."""
    if node.type == "BSDF_PRINCIPLED":
        return 1.0 - _principled_alpha(ev, i)
    if node.type == "BSDF_TRANSPARENT":
        return np.clip(ev.input(i, "Color", "color", _WHITE) @ LUMINANCE, 0.0, 1.0)
    return np.zeros(ev.n, np.float32)


def opacity(ev: Evaluation) -> np.ndarray:
    """(n,) float32 in [0, 1]: 1 - the transparent weight of the graph's closures (the mixing rule)."""
    t = np.zeros(ev.n, np.float32)
    for i, node, w in closure_leaves(ev):
        if node.type in ("BSDF_PRINCIPLED", "BSDF_TRANSPARENT"):
            t = t + w * _transparency(ev, i, node)
    return np.clip(1.0 - t, 0.0, 1.0).astype(np.float32)


def may_be_transparent(graph) -> bool:
    """Whether some point of ``graph`` may let the alpha test through (a Transparent BSDF in its
    closure tree, or a Principled BSDF whose Alpha is linked or below 1): static, no evaluation."""
    stack, seen = [graph.surface], set()
    while stack:
        link = stack.pop()
        if not isinstance(link, Link) or link.node in seen:
            continue
        seen.add(link.node)
        node = graph.nodes[link.node]
        if node.type in ("MIX_SHADER", "ADD_SHADER"):
            stack += [node.inputs.get("Shader"), node.inputs.get("Shader_001")]
        elif node.type == "BSDF_TRANSPARENT":
            return True
        elif node.type == "BSDF_PRINCIPLED":
            alpha = node.inputs.get("Alpha", 1.0)
            if isinstance(alpha, Link) or float(np.asarray(alpha, np.float64).mean()) < 1.0:
                return True
    return False


def _bsdf_normal(ev, i, node, ns):
    """A BSDF's Normal input: its link's unit vectors, or ``ns`` itself (the same object) when unlinked
    (an unlinked Normal socket's (0, 0, 0) means the shading normal)."""
    source = node.inputs.get("Normal")
    return _unit(ev.value(source, "vector"), ns) if isinstance(source, Link) else ns


def _leaf_row(ev, i, node):
    """The row of one closure leaf at the points (opacity 1) and its Normal: ``ev.inputs.ns``
    itself where the BSDF's Normal is unlinked, None for a closure without one (Emission)."""
    n, ns = ev.n, np.asarray(ev.inputs.ns, np.float32)
    zero3, zero = np.zeros((n, 3), np.float32), np.zeros(n, np.float32)
    no, yes = np.zeros(n, bool), np.ones(n, bool)
    one = np.ones(n, np.float32)
    kind = node.type
    if kind == "BSDF_PRINCIPLED":
        emission = (ev.input(i, "Emission Color", "color", _WHITE)
                    * ev.input(i, "Emission Strength", "float", 0.0)[:, None])
        row = MaterialTable.from_principled(
            ev.input(i, "Base Color", "color", _GREY), ev.input(i, "Roughness", "float", 0.5),
            ev.input(i, "Metallic", "float", 0.0), ev.input(i, "Specular IOR Level", "float", 0.5),
            ev.input(i, "Transmission Weight", "float", 0.0), ev.input(i, "IOR", "float", 1.5), emission, one)
        return row, _bsdf_normal(ev, i, node, ns)
    if kind == "BSDF_DIFFUSE":
        kd = np.clip(np.nan_to_num(ev.input(i, "Color", "color", _GREY)), 0.0, 1.0)
        return MaterialTable.from_lobes(kd, zero3, one, no, no, one, zero3, zero3, one), _bsdf_normal(ev, i, node, ns)
    if kind == "BSDF_GLOSSY":
        c = np.clip(np.nan_to_num(ev.input(i, "Color", "color", _GREY)), 0.0, 1.0)
        rough = np.clip(np.nan_to_num(ev.input(i, "Roughness", "float", 0.5), nan=0.5), 0.0, 1.0)
        mirror = rough < MIRROR_ROUGHNESS
        return (MaterialTable.from_lobes(zero3, c, rough ** 2, no, mirror, one, np.where(mirror[:, None], c, 0.0),
                                         zero3, one), _bsdf_normal(ev, i, node, ns))
    if kind in ("BSDF_GLASS", "BSDF_REFRACTION"):
        c = np.clip(np.nan_to_num(ev.input(i, "Color", "color", _WHITE)), 0.0, 1.0)
        ior = np.clip(np.nan_to_num(ev.input(i, "IOR", "float", 1.5 if kind == "BSDF_GLASS" else 1.45), nan=1.5),
                      1.0001, 10.0)
        return MaterialTable.from_lobes(zero3, zero3, one, yes, no, ior, c, zero3, one), _bsdf_normal(ev, i, node, ns)
    if kind == "EMISSION":
        le = np.clip(np.nan_to_num(ev.input(i, "Color", "color", _WHITE)
                                   * ev.input(i, "Strength", "float", 1.0)[:, None]), 0.0, None)
        return MaterialTable.from_lobes(zero3, zero3, one, no, no, one, zero3, le, one), None
    return None, None  # BSDF_TRANSPARENT: only its transparency


def evaluate(ev: Evaluation):
    """``(table, normal)``: the per-point rows (a ``MaterialTable`` of ``ev.n`` rows, opacity
    included) and unit shading normals (n, 3) of the graph's Surface closure (module docstring).

    A graph whose Surface is unlinked is black and opaque (Cycles); a value node that fails raises
    :class:`GraphError` (the caller keeps the material's constant row)."""
    n, ns, ng = ev.n, np.asarray(ev.inputs.ns, np.float32), np.asarray(ev.inputs.ng, np.float32)
    leaves = closure_leaves(ev)
    if len(leaves) == 1 and leaves[0][1].type != "BSDF_TRANSPARENT":  # one closure: its row as it is
        i, node, _ = leaves[0]
        row, normal = _leaf_row(ev, i, node)
        if node.type == "BSDF_PRINCIPLED":
            row.opacity = _principled_alpha(ev, i).astype(np.float32)
        return row, (ns if normal is None or normal is ns else facing(normal, ng))
    kd, f0, emission = (np.zeros((n, 3), np.float64) for _ in range(3))
    glass_tint, mirror_tint, normal = (np.zeros((n, 3), np.float64) for _ in range(3))
    spec, alpha, glass_w, glass_ior, mirror_w, transparent = (np.zeros(n, np.float64) for _ in range(6))
    bent = False
    for i, node, w in leaves:
        t = _transparency(ev, i, node)
        transparent += w * t
        row, leaf_normal = _leaf_row(ev, i, node)
        if row is None:
            continue
        a = w * (1.0 - t)                     # the leaf's opaque weight
        a3 = a[:, None]
        kd += a3 * row.kd
        f0 += a3 * row.f0
        emission += a3 * row.emission
        lum = (row.f0 @ LUMINANCE) * (row.spec_on | row.mirror)  # a mirror lobe narrows the mix's GGX
        spec += a * lum
        alpha += a * lum * row.alpha
        glass_w += a * row.glass
        glass_ior += a * row.glass * row.ior
        glass_tint += (a * row.glass)[:, None] * row.tint
        mirror_w += a * row.mirror
        mirror_tint += (a * row.mirror)[:, None] * row.tint
        if leaf_normal is not None:
            normal += a3 * leaf_normal
            bent = bent or leaf_normal is not ns
    opaque = np.clip(1.0 - transparent, 0.0, 1.0)
    inv = np.where(opaque > 0, 1.0 / np.maximum(opaque, 1e-30), 0.0)
    glass = glass_w * inv > 0.5
    mirror = ~glass & (mirror_w * inv > 0.5)
    ior = np.where(glass_w > 0, glass_ior / np.maximum(glass_w, 1e-30), 1.5)
    tint = np.where(glass[:, None], glass_tint / np.maximum(glass_w, 1e-30)[:, None],
                    np.where(mirror[:, None], mirror_tint / np.maximum(mirror_w, 1e-30)[:, None], 0.0))
    f0 = np.where(glass[:, None], 0.0, f0 * inv[:, None])
    ggx_alpha = np.where(spec > 0, alpha / np.maximum(spec, 1e-30), 0.25)
    table = MaterialTable.from_lobes(kd * inv[:, None], f0, ggx_alpha, glass, mirror, ior, tint,
                                     emission * inv[:, None], opaque)
    return table, (facing(_unit(normal, ns), ng) if bent else ns)


def register():
    """Put the closures' and Normal Map / Bump's sockets in ``graph.SUPPORTED`` (at import)."""
    for node_type, (inputs, outputs) in _CLOSURES.items():
        _graph.register(node_type, inputs, outputs)
    _graph.register("NORMAL_MAP", ("Strength", "Color"), ("Normal",), _normal_map)
    _graph.register("BUMP", ("Strength", "Distance", "Filter Width", "Height", "Normal"), ("Normal",), _bump)


register()
