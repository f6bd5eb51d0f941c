"""Camera rays and projections from a :class:`scene.Camera` (view and projection matrices).

Image convention everywhere in the core: arrays of shape (height, width, ...),
row 0 at the top of the picture, pixel (x, y) covering [x, x+1) x [y, y+1).
"""
from __future__ import annotations

import numpy as np

from .sampling import normalize


def inverse4(matrix):
    """Inverse of a 4 x 4 matrix by cofactors (float64).

    Not ``np.linalg.inv``: LAPACK's call through OpenBLAS took 4-6 ms instead of 10 us whenever
    other processes kept the cores busy (its threads wake up for a 4 x 4), several times a frame.
    """
    m = np.asarray(matrix, np.float64).ravel()
    inv = np.empty(16)
    inv[0] = m[5] * m[10] * m[15] - m[5] * m[11] * m[14] - m[9] * m[6] * m[15] + m[9] * m[7] * m[14] + m[13] * m[6] * m[11] - m[13] * m[7] * m[10]  # noqa: E501
    inv[4] = -m[4] * m[10] * m[15] + m[4] * m[11] * m[14] + m[8] * m[6] * m[15] - m[8] * m[7] * m[14] - m[12] * m[6] * m[11] + m[12] * m[7] * m[10]  # noqa: E501
    inv[8] = m[4] * m[9] * m[15] - m[4] * m[11] * m[13] - m[8] * m[5] * m[15] + m[8] * m[7] * m[13] + m[12] * m[5] * m[11] - m[12] * m[7] * m[9]  # noqa: E501
    inv[12] = -m[4] * m[9] * m[14] + m[4] * m[10] * m[13] + m[8] * m[5] * m[14] - m[8] * m[6] * m[13] - m[12] * m[5] * m[10] + m[12] * m[6] * m[9]  # noqa: E501
    inv[1] = -m[1] * m[10] * m[15] + m[1] * m[11] * m[14] + m[9] * m[2] * m[15] - m[9] * m[3] * m[14] - m[13] * m[2] * m[11] + m[13] * m[3] * m[10]  # noqa: E501
    inv[5] = m[0] * m[10] * m[15] - m[0] * m[11] * m[14] - m[8] * m[2] * m[15] + m[8] * m[3] * m[14] + m[12] * m[2] * m[11] - m[12] * m[3] * m[10]  # noqa: E501
    inv[9] = -m[0] * m[9] * m[15] + m[0] * m[11] * m[13] + m[8] * m[1] * m[15] - m[8] * m[3] * m[13] - m[12] * m[1] * m[11] + m[12] * m[3] * m[9]  # noqa: E501
    inv[13] = m[0] * m[9] * m[14] - m[0] * m[10] * m[13] - m[8] * m[1] * m[14] + m[8] * m[2] * m[13] + m[12] * m[1] * m[10] - m[12] * m[2] * m[9]  # noqa: E501
    inv[2] = m[1] * m[6] * m[15] - m[1] * m[7] * m[14] - m[5] * m[2] * m[15] + m[5] * m[3] * m[14] + m[13] * m[2] * m[7] - m[13] * m[3] * m[6]  # noqa: E501
    inv[6] = -m[0] * m[6] * m[15] + m[0] * m[7] * m[14] + m[4] * m[2] * m[15] - m[4] * m[3] * m[14] - m[12] * m[2] * m[7] + m[12] * m[3] * m[6]  # noqa: E501
    inv[10] = m[0] * m[5] * m[15] - m[0] * m[7] * m[13] - m[4] * m[1] * m[15] + m[4] * m[3] * m[13] + m[12] * m[1] * m[7] - m[12] * m[3] * m[5]  # noqa: E501
    inv[14] = -m[0] * m[5] * m[14] + m[0] * m[6] * m[13] + m[4] * m[1] * m[14] - m[4] * m[2] * m[13] - m[12] * m[1] * m[6] + m[12] * m[2] * m[5]  # noqa: E501
    inv[3] = -m[1] * m[6] * m[11] + m[1] * m[7] * m[10] + m[5] * m[2] * m[11] - m[5] * m[3] * m[10] - m[9] * m[2] * m[7] + m[9] * m[3] * m[6]  # noqa: E501
    inv[7] = m[0] * m[6] * m[11] - m[0] * m[7] * m[10] - m[4] * m[2] * m[11] + m[4] * m[3] * m[10] + m[8] * m[2] * m[7] - m[8] * m[3] * m[6]  # noqa: E501
    inv[11] = -m[0] * m[5] * m[11] + m[0] * m[7] * m[9] + m[4] * m[1] * m[11] - m[4] * m[3] * m[9] - m[8] * m[1] * m[7] + m[8] * m[3] * m[5]  # noqa: E501
    inv[15] = m[0] * m[5] * m[10] - m[0] * m[6] * m[9] - m[4] * m[1] * m[10] + m[4] * m[2] * m[9] + m[8] * m[1] * m[6] - m[8] * m[2] * m[5]  # noqa: E501
    det = m[0] * inv[0] + m[1] * inv[4] + m[2] * inv[8] + m[3] * inv[12]
    if det == 0 or not np.isfinite(det):
        raise np.linalg.LinAlgError("singular 4 x 4 matrix")
    return (inv / det).reshape(4, 4)


_FLOAT32_MAX = float(np.finfo(np.float32).max)


def view_problem(camera, subject="view"):
    """Why ``camera`` cannot be rendered, in one line for the user, or None where it can.

    A picture without pixels, a transform or projection with NaN or inf entries, a zero scale (the
    transform is singular) or a singular projection: the rays and projections below would raise
    ``LinAlgError`` or give NaN. The viewport shows a black frame with this line instead
    (``session.ViewportSession.step``); ``subject`` names the thing in the line ("view", "camera").
    """
    if int(camera.width) < 1 or int(camera.height) < 1:
        return f"the {subject} has no pixels ({camera.width} x {camera.height})"
    view = np.asarray(camera.view_matrix, np.float64)
    projection = np.asarray(camera.projection_matrix, np.float64)
    if view.shape != (4, 4) or projection.shape != (4, 4):
        return f"the {subject}'s matrices are not 4 x 4 ({view.shape}, {projection.shape})"
    # (the rays and projections are float32: a matrix beyond its range is as unusable as inf)
    with np.errstate(all="ignore"):
        combined = projection @ view
        for matrix, what in ((view, "transform"), (projection, "projection"), (combined, "projection")):
            if not (np.abs(matrix) < _FLOAT32_MAX).all():  # (False for NaN too)
                return f"the {subject}'s {what} is not finite"
        if _invertible(combined):
            return None
        if not _invertible(view):
            return f"the {subject}'s transform is singular (a zero scale?)"
        return f"the {subject}'s projection is singular"


def _invertible(matrix):
    """Whether the 4 x 4 ``matrix`` has an inverse within float32's range."""
    try:
        return bool((np.abs(inverse4(matrix)) < _FLOAT32_MAX).all())
    except np.linalg.LinAlgError:
        return False


def generate_rays(camera, px, py):
    """World-space rays through continuous pixel coordinates (px right, py down).

    Returns (origins, directions) as float32 (n, 3). Rays start on the near
    clipping plane, as Cycles' camera rays start at clip start; this serves
    perspective and orthographic projections alike.
    """
    inv = inverse4(camera.projection_matrix @ camera.view_matrix)
    x = 2.0 * np.asarray(px, np.float64) / camera.width - 1.0
    y = 1.0 - 2.0 * np.asarray(py, np.float64) / camera.height

    def unproject(z):  # inv @ (x, y, z, 1), written out (faster than an (n, 4) @ (4, 4) matmul)
        h = [x * inv[i, 0] + y * inv[i, 1] + (z * inv[i, 2] + inv[i, 3]) for i in range(4)]
        return np.stack([h[0] / h[3], h[1] / h[3], h[2] / h[3]], axis=1)

    near, far = unproject(-1.0), unproject(1.0)
    return near.astype(np.float32), normalize(far - near).astype(np.float32)


def project(camera, points):
    """World points (n, 3) -> (px, py, depth): continuous pixel coordinates and view-space distance along -Z.

    float32 with the view and projection fused into one 4x4 product (the render cache projects
    every cached point each frame).
    """
    pts = np.asarray(points, np.float32)
    m = (camera.projection_matrix @ camera.view_matrix).astype(np.float32)
    v = camera.view_matrix.astype(np.float32)
    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    # explicit multiply-adds: much faster than a (n, 3) @ (3, 3) matmul
    cx = x * m[0, 0] + y * m[0, 1] + z * m[0, 2] + m[0, 3]
    cy = x * m[1, 0] + y * m[1, 1] + z * m[1, 2] + m[1, 3]
    w = x * m[3, 0] + y * m[3, 1] + z * m[3, 2] + m[3, 3]
    view_z = x * v[2, 0] + y * v[2, 1] + z * v[2, 2] + v[2, 3]
    w = np.where(np.abs(w) > 1e-12, w, np.float32(1e-12))
    px = (cx / w + 1.0) * (0.5 * camera.width)
    py = (1.0 - cy / w) * (0.5 * camera.height)
    return px, py, -view_z


def orbit_cameras(camera, scene, frames, degrees):
    """Frame k: ``camera`` rotated about the world Z axis through the centre of the bounding box of the
    mesh geometry by degrees * k / (frames - 1), counter-clockwise seen from +Z."""
    from .scene import Camera  # noqa: PLC0415  (scene imports this module)

    b = scene.bounds()
    centre = np.zeros(3) if b is None else 0.5 * (np.asarray(b[0], np.float64) + np.asarray(b[1], np.float64))
    cam_to_world = np.linalg.inv(camera.view_matrix)
    out = []
    for k in range(frames):
        a = np.radians(degrees * k / max(frames - 1, 1))
        rz = np.eye(4)
        rz[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
        t, ti = np.eye(4), np.eye(4)
        t[:3, 3], ti[:3, 3] = centre, -centre
        m = t @ rz @ ti @ cam_to_world
        out.append(Camera(np.linalg.inv(m), camera.projection_matrix.copy(), camera.width, camera.height,
                          camera.is_ortho))
    return out


def zoom_cameras(camera, frames, magnification):
    """Frame k: ``camera`` with its image magnified by magnification ** (k / (frames - 1)) about the
    image centre (the focal length scaled, as a zoom lens does; the eye stays)."""
    from .scene import Camera  # noqa: PLC0415  (scene imports this module)

    out = []
    for k in range(frames):
        m = float(magnification) ** (k / max(frames - 1, 1))
        proj = np.asarray(camera.projection_matrix, np.float64).copy()
        # x and y of clip space scale by m: perspective (focal length) and orthographic (scale) alike
        proj[0, :] *= m
        proj[1, :] *= m
        out.append(Camera(camera.view_matrix.copy(), proj, camera.width, camera.height, camera.is_ortho))
    return out


def camera_path(camera, scene, motion):
    """The cameras of a motion: ``{"kind": "orbit", "degrees": D, "frames": F}`` (``orbit_cameras``) or
    ``{"kind": "zoom", "magnification": M, "frames": F}`` (``zoom_cameras``); the stress scenes name
    theirs (``sample_scenes.stress.CASES``)."""
    kind, frames = motion.get("kind", "orbit"), int(motion["frames"])
    if kind == "orbit":
        return orbit_cameras(camera, scene, frames, float(motion["degrees"]))
    if kind == "zoom":
        return zoom_cameras(camera, frames, float(motion["magnification"]))
    raise ValueError(f"unknown camera motion {kind!r} (orbit or zoom)")
