"""Per-point BSDF rows of a :class:`~ilv_engine.surface.Surface` where materials have node graphs,
and the opacity the tracer's alpha test asks for (issue 18).

``Shading.build(scene, table)`` is None for a scene of constant, opaque materials (the paper's
scenes): then nothing here runs. Otherwise :meth:`Shading.resolve` gives the points of graph
materials rows of their own (``s.bsdf`` = the scene's table followed by the per-point rows,
``s.row`` = the material's row for the other points, K + j for the j-th evaluated point) and the
shading normal of their BSDFs' Normal inputs, evaluating each graph once per batch on its points
(a loop over the materials present, never over points). :meth:`Shading.opacity` is the alpha
test's callback. A graph that raises keeps its material's constant row, with one message, and is
not evaluated again.

At the points a graph reads per-corner attributes (``scene.attributes[key][prim]``) interpolated
with the corner weights (1 - u - v, u, v) of the hit's barycentrics, as the corner normals are.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from .. import jit
from ..materials import concat_tables
from . import closures
from .graph import Evaluation, GraphError, GraphInputs


@dataclass
class SurfaceInputs(GraphInputs):
    """:class:`GraphInputs` at points on triangles, with what Normal Map and Bump need beyond them:
    the corner normals interpolated as stored (unnormalized, not flipped: Cycles' tangent-space
    frame) and ``offsets(delta) -> (inputs_x, inputs_y, dx, dy)``, the inputs at the points moved by
    ``dx``, ``dy`` (n, 3), two orthogonal steps of length ``delta`` ((n,) world units) in the plane
    of each point's triangle (the attributes extrapolated linearly over the triangle)."""
    normal_raw: np.ndarray | None = None
    offsets: Callable | None = None


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-30)


def _corners(w, data, prim):
    """(n, C) float32: the per-corner ``data`` (T, 3, C) of triangles ``prim`` (n,) interpolated
    with the corner weights ``w`` (n, 3) float32 (one compiled pass, no gathered copy)."""
    out = np.empty((len(prim), data.shape[2]), np.float32)
    if len(prim):
        _corners_kernel(data, prim, w, out)
    return out


@jit.kernel
def _corners_kernel(data, prim, w, out):
    """out[i] = w[i, 0] data[prim[i], 0] + w[i, 1] data[prim[i], 1] + w[i, 2] data[prim[i], 2]."""
    for i in range(prim.shape[0]):
        t = prim[i]
        w0, w1, w2 = w[i, 0], w[i, 1], w[i, 2]
        for c in range(out.shape[1]):
            out[i, c] = w0 * data[t, 0, c] + w1 * data[t, 1, c] + w2 * data[t, 2, c]


class Shading:
    """Per-point shading of a scene's graph materials and its cut-outs (module docstring).

    ``has_cutouts``: some triangle may be partly transparent (``cutout`` (T,) bool marks them:
    a material with a constant Alpha below 1, or a graph that may be transparent); ``messages``:
    the warnings met, each once."""

    def __init__(self, scene, table, graphs, cut_material):
        self.scene = scene
        self.table = table
        self.graphs = graphs
        k = len(table.kd)
        self._is_graph = np.zeros(k, bool)
        self._is_graph[list(graphs)] = True
        self.cut_material = cut_material
        self.cutout = cut_material[np.clip(scene.material_index, 0, k - 1)] if scene.triangle_count else \
            np.zeros(0, bool)
        self.has_cutouts = bool(self.cutout.any())
        self.messages: list[str] = []
        self._broken: set[int] = set()
        self._lock = threading.Lock()
        bounds = scene.bounds()
        self.diagonal = float(np.linalg.norm(bounds[1] - bounds[0])) if bounds is not None else 1.0
        self.diagonal = self.diagonal if np.isfinite(self.diagonal) and self.diagonal > 0 else 1.0

    @staticmethod
    def build(scene, material_table) -> "Shading | None":
        """The shading of ``scene`` over its material table, or None when no material has a graph
        and every material is opaque."""
        k = len(material_table.kd)
        graphs = {int(m): g for m, g in (scene.material_graphs or {}).items() if 0 <= int(m) < k}
        cut = np.asarray(material_table.opacity) < 1.0
        for m, graph in graphs.items():
            cut[m] |= closures.may_be_transparent(graph)
        if not graphs and not cut.any():
            return None
        return Shading(scene, material_table, graphs, cut)

    # -- messages and evaluation --------------------------------------------------------------
    def _note(self, lines):
        with self._lock:
            for line in lines:
                if line not in self.messages:
                    self.messages.append(line)

    def _evaluate(self, m, inputs, what):
        """``what(Evaluation)`` of material ``m``'s graph at ``inputs``, or None where the graph failed
        (now or before: then it keeps its constant row, and one message says why)."""
        if m in self._broken:
            return None
        graph = self.graphs[m]
        try:
            ev = Evaluation(graph, inputs)
            with np.errstate(all="ignore"):
                out = what(ev)
        except Exception as exc:  # noqa: BLE001 -- a user's graph never fails the render
            text = str(exc) if isinstance(exc, GraphError) else f"Material '{graph.name}': {type(exc).__name__}: {exc}"
            with self._lock:
                self._broken.add(m)
            self._note([f"{text}; it renders with its constant colours"])
            return None
        if ev.messages:
            self._note(ev.messages)
        return out

    def _inputs(self, prim, bary, wo=None, p=None, ns=None, ng=None, ng_raw=None):
        """:class:`SurfaceInputs` at barycentrics ``bary`` of triangles ``prim``. ``p``, ``ns``, ``ng``
        (facing ``wo``) and ``ng_raw`` are the Surface's when given, else derived from the triangles
        (``wo`` None: each point seen along its normal)."""
        scene = self.scene
        prim = np.asarray(prim, np.int64)
        bary = np.asarray(bary, np.float32)
        weights = np.column_stack([1.0 - bary[:, 0] - bary[:, 1], bary[:, 0], bary[:, 1]]).astype(np.float32)
        normal_raw = _corners(weights, scene.normals, prim)
        tri = None
        if ng_raw is None or p is None:
            tri = scene.triangles[prim]
            ng_raw = _unit(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])).astype(np.float32)
        if wo is None:
            wo = _unit(normal_raw).astype(np.float32)
        backfacing = np.einsum("ij,ij->i", ng_raw, wo) < 0
        if ng is None:
            ng = np.where(backfacing[:, None], -ng_raw, ng_raw)
        if ns is None:
            n = _unit(normal_raw) * np.where(backfacing, -1.0, 1.0)[:, None]
            ns = np.where((np.einsum("ij,ij->i", n, ng) > 0)[:, None], n, ng).astype(np.float32)
        if p is None:
            p = _corners(weights, scene.triangles, prim)
        attributes = scene.attributes

        def attribute(key, w=weights):
            data = attributes.get(key)
            if data is None or np.ndim(data) != 3 or len(data) != scene.triangle_count:  # absent, or misaligned
                return None
            return _corners(w, data, prim)

        def offsets(delta):
            """The inputs one step ``delta`` along two orthogonal directions of each triangle's plane."""
            t = scene.triangles[prim] if tri is None else tri
            e1, e2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
            delta = np.broadcast_to(np.asarray(delta, np.float32) * np.float32(self.diagonal), (len(prim),))
            g11, g12, g22 = (np.einsum("ij,ij->i", a, b) for a, b in ((e1, e1), (e1, e2), (e2, e2)))
            det = np.maximum(g11 * g22 - g12 * g12, 1e-30)
            out = []
            for axis in (_unit(e1), _unit(np.cross(ng_raw, e1))):
                step = (axis * delta[:, None]).astype(np.float32)
                r1, r2 = np.einsum("ij,ij->i", e1, step), np.einsum("ij,ij->i", e2, step)
                du, dv = (g22 * r1 - g12 * r2) / det, (g11 * r2 - g12 * r1) / det
                w = weights + np.column_stack([-du - dv, du, dv]).astype(np.float32)
                out.append(SurfaceInputs(p=p + step, ns=ns, ng=ng, wo=wo, attribute=lambda key, w=w: attribute(key, w),
                                         images=scene.images, backfacing=backfacing, normal_raw=normal_raw))
                out.append(step)
            return out[0], out[2], out[1], out[3]

        return SurfaceInputs(p=p, ns=ns, ng=ng, wo=wo, attribute=attribute, images=scene.images,
                             backfacing=backfacing, normal_raw=normal_raw, offsets=offsets)

    # -- the two queries ----------------------------------------------------------------------
    def resolve(self, s):
        """``s`` with per-point BSDF rows and shading normals at the points of graph materials
        (``s`` itself when it has none). Never raises for a bad graph (module docstring)."""
        if not self.graphs or not len(s.mat) or s.bary is None or s.prim is None:
            return s
        graph_points = self._is_graph[s.mat]
        if not graph_points.any():
            return s
        idx = np.nonzero(graph_points)[0]
        mats = s.mat[idx]
        present = np.nonzero(np.bincount(mats, minlength=len(self._is_graph)))[0]
        tables, offset = [self.table], len(self.table.kd)
        row = np.asarray(s.mat, np.int32).copy()
        ns, ns_raw = s.ns, s.ns_raw
        for m in present:
            sel = idx if len(present) == 1 else idx[mats == m]
            whole = len(sel) == len(s.mat)  # every point: no copies
            pick = (lambda a: a) if whole else (lambda a: np.take(a, sel, axis=0))
            inputs = self._inputs(*(pick(a) for a in (s.prim, s.bary, s.wo, s.p, s.ns, s.ng, s.ng_raw)))
            result = self._evaluate(int(m), inputs, closures.evaluate)
            if result is None:
                continue
            table, normal = result
            tables.append(table)
            row[sel] = offset + np.arange(len(sel), dtype=np.int32)
            offset += len(sel)
            if normal is not inputs.ns:
                if ns is s.ns:
                    ns, ns_raw = s.ns.copy(), s.ns_raw.copy()
                ns[sel] = normal
                # the stored orientation: ng = ng_raw on a front face, -ng_raw on a back face
                ns_raw[sel] = np.where(inputs.backfacing[:, None], -normal, normal)
        if len(tables) == 1:
            return s
        return replace(s, ns=ns, ns_raw=ns_raw, bsdf=concat_tables(tables), row=row)

    def opacity(self, prim, bary, wo=None) -> np.ndarray:
        """(n,) float32 in [0, 1]: the opacity of triangles ``prim`` at barycentrics ``bary`` (n, 2),
        seen from the unit directions ``wo`` (n, 3; None: along the normal): the constant rows'
        Alpha, the graph's (closures.opacity) for graph materials that may be transparent."""
        prim = np.asarray(prim, np.int64)
        k = len(self.table.kd)
        mat = np.clip(self.scene.material_index[prim], 0, k - 1)
        out = self.table.opacity[mat].astype(np.float32)
        evaluated = self._is_graph[mat] & self.cut_material[mat]
        if evaluated.any():
            idx = np.nonzero(evaluated)[0]
            bary = np.asarray(bary, np.float32)
            for m in np.nonzero(np.bincount(mat[idx], minlength=k))[0]:
                sel = idx[mat[idx] == m]
                inputs = self._inputs(prim[sel], bary[sel], None if wo is None else np.asarray(wo, np.float32)[sel])
                a = self._evaluate(int(m), inputs, closures.opacity)
                if a is not None:
                    out[sel] = a
        return out
