"""The scene model: everything the method needs, as flat numpy arrays.

No bpy object lives here. ``export.py`` fills a :class:`SceneModel` from a
depsgraph; tests and benchmarks may also build one by hand.

Conventions (all world space, Blender's Z-up, right-handed, metres):

* ``triangles``   (T, 3, 3) float32: the three vertex positions of each triangle.
* ``normals``     (T, 3, 3) float32: the shading normal at each corner, unit length,
  as Blender computes it (smooth, flat or custom split normals).
* ``material_index`` (T,) int32 into :class:`Materials`.
* ``object_index``   (T,) int32 into ``object_names`` (one entry per instance).

Materials are reduced to the few numbers the method uses (see ``materials.py``
for the BSDF built from them).  Lights keep Blender's own values (power in
watts, sizes in metres); ``lights.py`` turns them into radiance with Cycles'
conventions.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Light kinds.
POINT, SPOT, AREA, SUN = 0, 1, 2, 3
LIGHT_KIND_NAMES = {"POINT": POINT, "SPOT": SPOT, "AREA": AREA, "SUN": SUN}
# Area light shapes.
RECTANGLE, ELLIPSE = 0, 1
# The largest light power (W, or W/m^2 for a sun) a light keeps: float32 holds 3.4e38, and what
# multiplies a light's power on its way to a pixel (1/r^2 of a small light, 1/d^2, the sums of a
# gather) needs the rest of that range. ``Lights.add`` clamps to it; the export says so.
LIGHT_POWER_MAX = 1e20


@dataclass
class Materials:
    """One row per material (struct of arrays)."""

    names: list = field(default_factory=list)
    base_color: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    emission: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))  # radiance (color x strength)
    roughness: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    metallic: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    specular: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))  # Principled "Specular IOR Level" (0.5 neutral)
    transmission: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    ior: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    alpha: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))  # Principled "Alpha" (1 opaque)

    def __len__(self):
        return len(self.names)

    def add(self, name, base_color=(0.8, 0.8, 0.8), emission=(0.0, 0.0, 0.0), roughness=0.5,
            metallic=0.0, specular=0.5, transmission=0.0, ior=1.5, alpha=1.0):
        """Append one material and return its index."""
        self.names.append(name)
        self.base_color = np.vstack([self.base_color, np.asarray(base_color, np.float32)[:3]])
        self.emission = np.vstack([self.emission, np.asarray(emission, np.float32)[:3]])
        for attr, value in (("roughness", roughness), ("metallic", metallic), ("specular", specular),
                            ("transmission", transmission), ("ior", ior), ("alpha", alpha)):
            setattr(self, attr, np.append(getattr(self, attr), np.float32(value)))
        return len(self.names) - 1


@dataclass
class Lights:
    """Blender lights, one row each, in Blender's units.

    ``power`` is colour x Power (W) for point, spot and area lights and colour x
    Strength (W/m^2) for sun lights, within +-``LIGHT_POWER_MAX``. ``direction`` is the
    emitting axis (the light object's -Z). ``axis_u``/``axis_v`` are the area light's unit local
    X/Y axes.
    """

    kind: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))
    position: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    direction: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    axis_u: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    axis_v: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    power: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    radius: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))  # point / spot: shadow_soft_size
    size_u: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))  # area: full size along axis_u
    size_v: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    shape: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))  # area: RECTANGLE or ELLIPSE
    spot_size: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))  # full cone angle (radians)
    spot_blend: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    angle: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))  # sun: angular diameter (radians)
    # point / spot: Cycles' "Soft Falloff" (default on): a disk of the radius facing the shading point;
    # off: a sphere.
    soft_falloff: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    camera_visible: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # Object > Visibility > Camera
    names: list = field(default_factory=list)

    def __len__(self):
        return len(self.kind)

    def add(self, kind, position=(0, 0, 0), direction=(0, 0, -1), axis_u=(1, 0, 0), axis_v=(0, 1, 0),
            power=(1, 1, 1), radius=0.0, size_u=1.0, size_v=1.0, shape=RECTANGLE,
            spot_size=np.pi / 4, spot_blend=0.15, angle=0.0, soft_falloff=True, camera_visible=False,
            name="Light"):
        """Append one light (``kind`` is POINT, SPOT, AREA or SUN) and return its index."""
        self.names.append(name)
        self.kind = np.append(self.kind, np.int8(kind))
        for attr, value in (("position", position), ("direction", direction), ("axis_u", axis_u),
                            ("axis_v", axis_v), ("power", power)):
            v = np.asarray(value, np.float64)
            if attr in ("direction", "axis_u", "axis_v"):
                v = v / max(np.linalg.norm(v), 1e-30)
            elif attr == "power":  # finite in float32, whatever the caller gave, its colour kept
                v = np.nan_to_num(v, nan=0.0)  # inf: the largest float64, scaled down below
                peak = np.abs(v).max()
                if peak > LIGHT_POWER_MAX:
                    v = v * (LIGHT_POWER_MAX / peak)
            setattr(self, attr, np.vstack([getattr(self, attr), v.astype(np.float32)[None]]))
        for attr, value in (("radius", radius), ("size_u", size_u), ("size_v", size_v),
                            ("spot_size", spot_size), ("spot_blend", spot_blend), ("angle", angle)):
            setattr(self, attr, np.append(getattr(self, attr), np.float32(value)))
        self.shape = np.append(self.shape, np.int8(shape))
        self.soft_falloff = np.append(self.soft_falloff, bool(soft_falloff))
        self.camera_visible = np.append(self.camera_visible, bool(camera_visible))
        return len(self.kind) - 1


@dataclass
class Camera:
    """A pinhole or orthographic camera given by its matrices (OpenGL conventions).

    ``view_matrix`` maps world to camera space (camera looks down -Z, +Y up);
    ``projection_matrix`` maps camera space to clip space. Both the scene camera
    (``Object.calc_matrix_camera``) and a viewport (``RegionView3D.view_matrix`` /
    ``window_matrix``) give these two matrices, so one type serves F12 and the viewport.
    """

    view_matrix: np.ndarray
    projection_matrix: np.ndarray
    width: int
    height: int
    is_ortho: bool = False

    def relative_to(self, origin):
        """This camera (given in world space) in a scene model's coordinates, which are measured
        from the world point ``origin`` (``SceneModel.origin``); itself when ``origin`` is zero."""
        origin = np.asarray(origin, np.float64)
        if not origin.any():
            return self
        shift = np.eye(4)
        shift[:3, 3] = origin
        return Camera(np.asarray(self.view_matrix, np.float64) @ shift, self.projection_matrix, self.width,
                      self.height, self.is_ortho)

    @property
    def position(self):
        """World-space eye position (perspective) or a point on the view axis (orthographic)."""
        from .camera import inverse4  # noqa: PLC0415

        return inverse4(self.view_matrix)[:3, 3]

    @staticmethod
    def look_at(eye, target, up=(0, 0, 1), fov_deg=39.6, width=64, height=64, near=0.01, far=1000.0,
                ortho_scale=None):
        """A camera from an eye point and a target (tests and benchmarks)."""
        eye, target, up = (np.asarray(a, np.float64) for a in (eye, target, up))
        f = target - eye
        f /= np.linalg.norm(f)
        r = np.cross(f, up)
        r /= np.linalg.norm(r)
        u = np.cross(r, f)
        view = np.eye(4)
        view[0, :3], view[1, :3], view[2, :3] = r, u, -f
        view[:3, 3] = -view[:3, :3] @ eye
        aspect = width / height
        proj = np.zeros((4, 4))
        if ortho_scale is None:
            # Blender's sensor fit AUTO: the field of view spans the larger dimension.
            t = np.tan(np.radians(fov_deg) / 2)
            tx, ty = (t, t / aspect) if aspect >= 1 else (t * aspect, t)
            proj[0, 0], proj[1, 1] = 1 / tx, 1 / ty
            proj[2, 2] = -(far + near) / (far - near)
            proj[2, 3] = -2 * far * near / (far - near)
            proj[3, 2] = -1
        else:
            hx, hy = (ortho_scale / 2, ortho_scale / 2 / aspect) if aspect >= 1 else (ortho_scale / 2 * aspect, ortho_scale / 2)
            proj[0, 0], proj[1, 1] = 1 / hx, 1 / hy
            proj[2, 2] = -2 / (far - near)
            proj[2, 3] = -(far + near) / (far - near)
            proj[3, 3] = 1
        return Camera(view, proj, int(width), int(height), ortho_scale is not None)


@dataclass
class SceneModel:
    triangles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3), np.float32))
    normals: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3), np.float32))
    material_index: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    object_index: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    object_names: list = field(default_factory=list)
    materials: Materials = field(default_factory=Materials)
    lights: Lights = field(default_factory=Lights)
    world: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))  # background radiance
    # -- what textured materials and image worlds need (empty for a scene of constant materials) --
    # per-corner attributes, each (T, 3, C) float32 aligned with ``triangles``: "uv:<map>" (C=2),
    # "tangent:<map>" (C=4: world tangent xyz, bitangent sign), "generated" and "object" (C=3)
    attributes: dict = field(default_factory=dict)
    images: list = field(default_factory=list)            # textures.images.ImageTexture, shared by index
    material_graphs: dict = field(default_factory=dict)   # material row -> textures.graph.ShaderGraph
    environment: object = None                            # environment.Environment (an image world) or None
    camera: Camera | None = None
    messages: list = field(default_factory=list)  # warnings for the user (one per problem)
    # the world point (float64) the model's coordinates are measured from: zero near the origin,
    # the scene's rounded centre far from it (see ``recentred_origin``), so float32 keeps its precision
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float64))

    @property
    def triangle_count(self):
        return int(self.triangles.shape[0])

    def add_mesh(self, triangles, material, normals=None, name="Mesh", attributes=None):
        """Append world-space triangles (n, 3, 3) with one material; flat normals if none given.

        ``attributes``: per-corner arrays (n, 3, C) by key (``SceneModel.attributes``); a key the
        scene lacks is created with zeros for the triangles before, a key missing here gets zeros."""
        tris = np.asarray(triangles, np.float32).reshape(-1, 3, 3)
        if normals is None:
            n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
            normals = np.repeat(n[:, None, :], 3, axis=1)
        self.object_names.append(name)
        self.triangles = np.concatenate([self.triangles, tris])
        self.normals = np.concatenate([self.normals, np.asarray(normals, np.float32).reshape(-1, 3, 3)])
        self.material_index = np.concatenate([self.material_index, np.full(len(tris), material, np.int32)])
        self.object_index = np.concatenate([self.object_index, np.full(len(tris), len(self.object_names) - 1, np.int32)])
        attributes = attributes or {}
        for key in set(self.attributes) | set(attributes):
            width = (attributes[key] if key in attributes else self.attributes[key]).shape[-1]
            before = self.attributes.get(key, np.zeros((len(self.triangles) - len(tris), 3, width), np.float32))
            new = np.asarray(attributes.get(key, np.zeros((len(tris), 3, width))), np.float32).reshape(-1, 3, width)
            self.attributes[key] = np.concatenate([before, new])

    def bounds(self):
        """(min, max) corners of the triangles' bounding box, or None for an empty scene."""
        if self.triangle_count == 0:
            return None
        pts = self.triangles.reshape(-1, 3)
        return pts.min(axis=0), pts.max(axis=0)


# float32's relative precision: a step of a value v is at most v x 2^-23, its rounding half that.
FLOAT32_ROUNDING = 2.0 ** -24


def nondegenerate(tris, area2=None):
    """(T,) bool: which triangles (T, 3, 3) of finite corners have a shape float32 resolves
    (``area2``: their |v1 - v0 x v2 - v0| if known).

    A triangle is kept when its height (over its longest edge) is above both roundings that could
    have made it: that of the cross product of its float32 edges (``FLOAT32_ROUNDING`` x the longest
    edge: thinner, its normal is noise) and that of its corners' coordinates across the edge
    (``FLOAT32_ROUNDING`` x sum_c |h_c| max |p_c|, h the unit direction of the height). Both are
    relative to the triangle, never to its distance from the origin alone: a 1 m cube at x = 1e7
    keeps its 12 triangles, a 1 mm strip along x at x = 1e6 too (its y coordinates are exact)."""
    t = np.asarray(tris, np.float32)
    if not len(t):
        return np.zeros(0, bool)
    edges = np.stack([t[:, 1] - t[:, 0], t[:, 2] - t[:, 1], t[:, 0] - t[:, 2]], axis=1)  # (T, 3, 3)
    length2 = np.einsum("tij,tij->ti", edges, edges)
    longest_edge = edges[np.arange(len(t)), length2.argmax(axis=1)]
    longest = np.sqrt(length2.max(axis=1))
    normal = np.cross(edges[:, 0], -edges[:, 2])
    if area2 is None:
        area2 = np.linalg.norm(normal, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        across = np.cross(normal / area2[:, None], longest_edge / longest[:, None])   # (T, 3) unit height direction
        rounding = np.einsum("tc,tc->t", np.abs(np.nan_to_num(across)), np.abs(t).max(axis=1))
    height = area2 / np.maximum(longest, np.float32(1e-30))
    return (area2 > 0) & (height > FLOAT32_ROUNDING * np.maximum(longest, rounding))


def clean_geometry(triangles, normals, *extra):
    """Drop triangles with non-finite or zero-area geometry (:func:`nondegenerate`) and repair bad normals.

    Returns ``(triangles, normals, extra..., dropped_nonfinite, dropped_degenerate)``.
    A non-finite or zero-length shading normal is replaced by the geometric normal.
    """
    tris = np.asarray(triangles, np.float32)
    finite = np.isfinite(tris).all(axis=(1, 2))
    ng = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    area2 = np.linalg.norm(np.where(finite[:, None], ng, 0.0), axis=1)
    flat = nondegenerate(np.where(finite[:, None, None], tris, np.float32(0.0)), area2)
    keep = finite & flat & (area2 > 0)
    tris, ng = tris[keep], ng[keep] / area2[keep, None]
    nrm = np.asarray(normals, np.float32)[keep]
    length = np.linalg.norm(nrm, axis=2)
    bad = ~np.isfinite(length) | (length < 1e-6)
    nrm = np.where(bad[..., None], ng[:, None, :], nrm / np.where(bad, 1.0, length)[..., None])
    out = [tris, nrm.astype(np.float32)] + [np.asarray(e)[keep] for e in extra]
    return (*out, int((~finite).sum()), int((finite & ~keep).sum()))


# Scenes whose coordinates all stay within this many metres of the world origin are modelled as
# they are (float32 resolves 0.5 mm there); farther ones are measured from a point near their centre.
NEAR_ORIGIN = 4096.0


def recentred_origin(lo, hi):
    """The point (float64) a scene model with world bounds ``lo`` .. ``hi`` is measured from: zero
    for a scene near the world origin (every scene model then is exactly as before), else the
    bounds' centre rounded to a grid as coarse as the scene's extent (a power of two), so that an
    edit that moves an object a little keeps the same origin and the caches built in it.

    float32 has 24 bits: at x = 1e6 it resolves 6 cm, at 1e7 1 m, so a 1 m cube of a
    geo-referenced scene would be a few float32 steps wide; measured from its centre, it keeps
    float32's full precision (Cycles renders such scenes well; its BVH is relative in effect)."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()) or max(np.abs(lo).max(), np.abs(hi).max()) <= NEAR_ORIGIN:
        return np.zeros(3, np.float64)
    grid = 2.0 ** np.ceil(np.log2(max(float((hi - lo).max()), 1.0)))
    return np.round((lo + hi) / 2.0 / grid) * grid


def fingerprint(scene: SceneModel, *extra) -> str:
    """A digest of everything that light transport depends on except the camera.

    Two scene models with the same fingerprint have the same geometry, materials,
    lights and world, so caches of indirect light computed for one hold for the other.
    ``extra`` adds settings that change what is cached (bounce limits, gather sizes ...).
    """
    import hashlib  # noqa: PLC0415

    h = hashlib.blake2b(digest_size=16)
    m, lt = scene.materials, scene.lights
    arrays = [scene.origin, scene.triangles, scene.normals, scene.material_index, scene.world,
              m.base_color, m.emission, m.roughness, m.metallic, m.specular, m.transmission, m.ior, m.alpha,
              lt.kind, lt.position, lt.direction, lt.axis_u, lt.axis_v, lt.power, lt.radius, lt.size_u,
              lt.size_v, lt.shape, lt.spot_size, lt.spot_blend, lt.angle, lt.soft_falloff]
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    for key in sorted(scene.attributes):
        a = np.ascontiguousarray(scene.attributes[key])
        h.update(f"{key}{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    for row in sorted(scene.material_graphs):
        h.update(f"graph{row}:{scene.material_graphs[row].digest()}".encode())
    for image in scene.images:
        h.update(image.digest.encode())
    if scene.environment is not None:
        h.update(scene.environment.digest.encode())
    h.update(repr(extra).encode())
    return h.hexdigest()
