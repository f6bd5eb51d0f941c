"""Scene edits: what changed between two scene models, and which cached light it can affect.

The paper leaves moving objects to future work. Here an edit of some objects (moved,
reshaped, or given other material values) keeps every cached point and ILV record that
the change cannot reach, and drops the rest:

* **changed region**: the world boxes of each changed object before and after the edit;
* a render-cache **point** is dropped when it lies in or next to such a box (the object
  itself, the surfaces it touches), when its shadow segment to a light crosses one (its
  direct light may change), or when a box covers more than ``solid_angle`` steradians of
  the hemisphere above it (its indirect light may change by more than a few per cent);
* an ILV **record** is dropped on the last two tests (its gather saw that part of the
  hemisphere), a record inside a box too;
* points that the object now hides from the current camera are dropped as well, and the
  session ray-tests older points behind the changed region in later frames (``Session``).

A change of the lights, the world, or the material table itself (materials added or
removed) changes the light everywhere: every point and record goes (``full``).

A box's solid angle is taken as its projected area over the squared distance; the
indirect light arriving from a region of solid angle omega is at most about omega / pi of
the irradiance where that region is no brighter than the average, so the default 0.1 sr keeps
records whose indirect light could change by about 3 % or less (emissive objects are not
treated this way: an edit of one rebuilds everything).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .scene import AREA, SUN

SOLID_ANGLE = 0.1    # steradians: a changed region smaller than this, seen from a point, keeps it
NEAR_MARGIN = 0.02   # boxes grow by this share of the scene's diagonal for the "in or next to" test


@dataclass
class SceneEdit:
    full: bool                                  # every cached point and record must go
    reason: str = ""
    objects: list = field(default_factory=list)  # names of the changed objects
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))  # (k, 2, 3) min/max corners
    new_boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))  # the boxes after the edit
    points_dropped: int = 0   # filled in by the session that applied the edit
    points_kept: int = 0
    records_dropped: int = 0

    @property
    def empty(self):
        return not self.full and len(self.boxes) == 0


def _lights_equal(a, b):
    names = ("kind", "position", "direction", "axis_u", "axis_v", "power", "radius", "size_u", "size_v", "shape",
             "spot_size", "spot_blend", "angle", "soft_falloff", "camera_visible")
    return len(a) == len(b) and all(np.array_equal(getattr(a, n), getattr(b, n)) for n in names)


def _materials_equal_rows(old, new):
    """Per material row, whether it is unchanged (None when the table itself changed): its
    constants, and for a textured material its node graph and the pixels of the images it reads,
    so that an edit of one image or one node value reaches only the objects using it."""
    a, b = old.materials, new.materials
    if a.names != b.names:
        return None
    same = np.ones(len(a), bool)
    for n in ("base_color", "emission", "roughness", "metallic", "specular", "transmission", "ior", "alpha"):
        x, y = getattr(a, n, None), getattr(b, n, None)
        if x is None or y is None:
            continue
        same &= (x == y).reshape(len(a), -1).all(axis=1)
    for row in range(len(a)):
        if same[row] and material_key(old, row) != material_key(new, row):
            same[row] = False
    return same


def material_key(scene, row):
    """What a material's per-point shading depends on beyond its constant row: its graph's digest
    and the digests of the images the graph reads (None for a constant material)."""
    graph = scene.material_graphs.get(row)
    if graph is None:
        return None
    images = sorted({node.props.get("image") for node in graph.nodes
                     if isinstance(node.props.get("image"), int)})
    return graph.digest(), tuple(scene.images[i].digest for i in images if 0 <= i < len(scene.images))


def _objects(scene):
    """name -> (triangles, normals, material_index, per-corner attributes) of each object (names
    repeat for instances: kept apart)."""
    out = {}
    order = np.argsort(scene.object_index, kind="stable")
    idx = scene.object_index[order]
    starts = np.searchsorted(idx, np.arange(len(scene.object_names) + 1))
    for i, name in enumerate(scene.object_names):
        sel = order[starts[i]:starts[i + 1]]
        key = name
        k = 1
        while key in out:  # the same name twice (instances): number them
            key, k = f"{name}#{k}", k + 1
        attrs = tuple((k, scene.attributes[k][sel]) for k in sorted(scene.attributes))
        out[key] = (scene.triangles[sel], scene.normals[sel], scene.material_index[sel], attrs)
    return out


def _attributes_equal(a, b):
    return len(a) == len(b) and all(ka == kb and np.array_equal(va, vb) for (ka, va), (kb, vb) in zip(a, b))


def _digest(environment):
    return None if environment is None else environment.digest


def _box(tris):
    pts = np.asarray(tris, np.float64).reshape(-1, 3)
    return np.stack([pts.min(axis=0), pts.max(axis=0)])


def diff_scenes(old, new) -> SceneEdit:
    """What changed from scene model ``old`` to ``new`` (the camera is not compared)."""
    if old is None:
        return SceneEdit(True, "no scene before")
    if not np.array_equal(old.origin, new.origin):
        return SceneEdit(True, "the scene's coordinates are measured from another point")
    if not np.array_equal(old.world, new.world) or _digest(old.environment) != _digest(new.environment):
        return SceneEdit(True, "the world changed")
    if not _lights_equal(old.lights, new.lights):
        return SceneEdit(True, "a light changed")
    same_rows = _materials_equal_rows(old, new)
    if same_rows is None:
        return SceneEdit(True, "materials were added or removed")
    a, b = _objects(old), _objects(new)
    names, boxes, new_boxes = [], [], []
    for name in sorted(set(a) | set(b)):
        before, after = a.get(name), b.get(name)
        if before is not None and after is not None:
            same = (np.array_equal(before[0], after[0]) and np.array_equal(before[1], after[1])
                    and np.array_equal(before[2], after[2]) and bool(same_rows[after[2]].all())
                    and _attributes_equal(before[3], after[3]))
            if same:
                continue
        if before is not None and len(before[0]):
            boxes.append(_box(before[0]))
        if after is not None and len(after[0]):
            boxes.append(_box(after[0]))
            new_boxes.append(_box(after[0]))
        names.append(name)
    emitters = (old.materials.emission > 0).any(axis=1) | (new.materials.emission > 0).any(axis=1)
    for name in names:
        for model in (a, b):
            if name in model and emitters[np.unique(model[name][2])].any():
                # an emitter moved or changed: its light reaches everything it can see
                return SceneEdit(True, f"an emissive object changed ({name})", names)
    return SceneEdit(False, "objects changed" if names else "nothing that light depends on", names,
                     np.array(boxes).reshape(-1, 2, 3), np.array(new_boxes).reshape(-1, 2, 3))


# -- which cached light an edit can reach ---------------------------------------------------
def _inside(points, boxes, margin):
    """(n,) bool: the point lies inside any box grown by ``margin``."""
    out = np.zeros(len(points), bool)
    for lo, hi in boxes:
        out |= ((points >= lo - margin) & (points <= hi + margin)).all(axis=1)
    return out


def _segments_cross(origins, targets, boxes, grow):
    """(n,) bool: the segment origin -> target (or ray, where target is inf along a direction:
    pass ``targets`` as far points) crosses any box grown by ``grow`` (slab test)."""
    d = targets - origins
    out = np.zeros(len(origins), bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / np.where(np.abs(d) > 1e-30, d, 1e-30)
        for lo, hi in boxes:
            t0 = (lo - grow - origins) * inv
            t1 = (hi + grow - origins) * inv
            tmin = np.minimum(t0, t1).max(axis=1)
            tmax = np.maximum(t0, t1).min(axis=1)
            out |= (tmax >= np.maximum(tmin, 0.0)) & (tmin <= 1.0)
    return out


def _sees(points, normals, boxes, solid_angle):
    """(n,) bool: a box covers more than ``solid_angle`` of the hemisphere above the point.

    The box's solid angle is its projected area over the squared distance, (|v_x| s_y s_z +
    |v_y| s_x s_z + |v_z| s_x s_y) / d^2 for the unit direction v to its centre (exact for far
    boxes, and within the bounding sphere's 2 pi (1 - cos) otherwise); within 1.5 bounding
    radii a point always counts. Points without a normal see the whole sphere of directions.
    """
    out = np.zeros(len(points), bool)
    for lo, hi in boxes:
        c = 0.5 * (lo + hi)
        size = hi - lo
        r = 0.5 * float(np.linalg.norm(size))
        v = c - points
        d = np.linalg.norm(v, axis=1)
        u = v / np.maximum(d, 1e-12)[:, None]
        area = (np.abs(u[:, 0]) * size[1] * size[2] + np.abs(u[:, 1]) * size[0] * size[2]
                + np.abs(u[:, 2]) * size[0] * size[1])
        omega = area / np.maximum(d * d, 1e-24)
        ratio = np.clip(r / np.maximum(d, 1e-12), 0.0, 1.0)
        omega = np.minimum(omega, 2.0 * np.pi * (1.0 - np.sqrt(1.0 - ratio * ratio)))
        above = np.einsum("ij,ij->i", v, normals) > -r  # some of the box lies above the tangent plane
        out |= (d <= 1.5 * r) | ((omega > solid_angle) & above)
    return out


def _light_targets(lights, points, far):
    """For each light: (targets (n, 3), grow): where its shadow segments end, and how much the
    boxes must grow so that the centre segment's test covers segments to any point of the light."""
    out = []
    for i in range(len(lights)):
        kind = int(lights.kind[i])
        if kind == SUN:
            d = -np.asarray(lights.direction[i], np.float64)
            grow = far * np.sin(min(0.5 * float(lights.angle[i]), np.pi / 2))
            out.append((points + far * d[None, :], grow))
            continue
        if kind == AREA:
            grow = 0.5 * float(np.hypot(lights.size_u[i], lights.size_v[i]))
        else:
            grow = float(lights.radius[i])
        out.append((np.broadcast_to(np.asarray(lights.position[i], np.float64), points.shape), grow))
    return out


def affected_points(edit: SceneEdit, positions, normals, lights, diagonal, solid_angle=SOLID_ANGLE):
    """(n,) bool: render-cache points whose radiance the edit can change (see the module notes)."""
    p = np.asarray(positions, np.float64)
    n = np.asarray(normals, np.float64)
    if edit.full:
        return np.ones(len(p), bool)
    if len(edit.boxes) == 0 or len(p) == 0:
        return np.zeros(len(p), bool)
    surface = (n * n).sum(axis=1) > 0  # background points (no normal) see no light but the world's
    hit = _inside(p, edit.boxes, NEAR_MARGIN * diagonal)
    hit |= surface & _sees(p, n, edit.boxes, solid_angle)
    far = 4.0 * diagonal
    for targets, grow in _light_targets(lights, p, far):
        hit |= surface & _segments_cross(p, targets, edit.boxes, grow)
    return hit


def affected_records(edit: SceneEdit, positions, normals, diagonal, solid_angle=SOLID_ANGLE):
    """(n,) bool: ILV records whose gather saw the changed region (or that lie in it)."""
    p = np.asarray(positions, np.float64)
    if edit.full:
        return np.ones(len(p), bool)
    if len(edit.boxes) == 0 or len(p) == 0:
        return np.zeros(len(p), bool)
    return _inside(p, edit.boxes, NEAR_MARGIN * diagonal) | _sees(p, np.asarray(normals, np.float64), edit.boxes,
                                                                    solid_angle)


def hidden_from(camera_eye, positions, boxes, is_ortho=False, view_dir=None):
    """(n,) bool: points whose line of sight to the eye crosses any of ``boxes`` (the changed
    objects' new places may now hide them)."""
    p = np.asarray(positions, np.float64)
    if len(boxes) == 0 or len(p) == 0:
        return np.zeros(len(p), bool)
    if is_ortho:
        targets = p - 1e6 * np.asarray(view_dir, np.float64)[None, :]
    else:
        targets = np.broadcast_to(np.asarray(camera_eye, np.float64), p.shape)
    # the segment starts just off the point, so a point on the box's surface is not hidden by itself
    start = p + 1e-4 * (targets - p)
    return _segments_cross(start, targets, boxes, 0.0)
