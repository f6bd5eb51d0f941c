"""Camera rays and projection (the image convention the integrator tests rely on)."""
import numpy as np

from ilv_engine.camera import generate_rays, project
from ilv_engine.scene import Camera


def test_perspective_rays_and_projection_round_trip():
    cam = Camera.look_at((1, -4, 2), (0, 0, 0.5), fov_deg=50, width=16, height=10)
    _, d = generate_rays(cam, np.array([8.0]), np.array([5.0]))
    f = -np.array([1, -4, 2.0]) + [0, 0, 0.5]
    np.testing.assert_allclose(d[0], f / np.linalg.norm(f), atol=1e-6)
    # the horizontal field of view spans the wider side (sensor fit AUTO)
    _, edge = generate_rays(cam, np.array([0.0, 16.0]), np.array([5.0, 5.0]))
    ang = np.degrees(np.arccos(np.clip(edge[0] @ edge[1], -1, 1)))
    np.testing.assert_allclose(ang, 50, atol=1e-3)
    rng = np.random.default_rng(0)
    px, py = rng.uniform(0, 16, 50), rng.uniform(0, 10, 50)
    o, d = generate_rays(cam, px, py)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1, atol=1e-6)
    pts = o + d * rng.uniform(1, 5, (50, 1))
    qx, qy, depth = project(cam, pts)
    np.testing.assert_allclose(qx, px, atol=1e-3)
    np.testing.assert_allclose(qy, py, atol=1e-3)
    assert np.all(depth > 0)
    # row 0 is the top of the picture: +Z world up projects to smaller py
    top = project(cam, np.array([[0, 0, 1.5]]))[1][0]
    bottom = project(cam, np.array([[0, 0, -0.5]]))[1][0]
    assert top < 5 < bottom


def test_orthographic_rays_are_parallel():
    cam = Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), width=8, height=4, ortho_scale=2.0)
    assert cam.is_ortho
    o, d = generate_rays(cam, np.array([0.0, 8.0, 4.0]), np.array([2.0, 2.0, 0.0]))
    np.testing.assert_allclose(d, np.tile([0, 0, -1], (3, 1)), atol=1e-6)
    np.testing.assert_allclose(o[:, :2], [[-1, 0], [1, 0], [0, 0.5]], atol=1e-6)


def test_inverse4_matches_numpy_and_refuses_singular_matrices():
    import pytest

    from ilv_engine.camera import inverse4

    rng = np.random.default_rng(4)
    for _ in range(20):
        m = rng.normal(size=(4, 4))
        assert np.allclose(inverse4(m), np.linalg.inv(m), rtol=1e-9, atol=1e-9)
    c = Camera.look_at((1.0, -3.0, 2.0), (0.0, 0.0, 0.5), fov_deg=40, width=8, height=6)
    assert np.allclose(inverse4(c.view_matrix) @ c.view_matrix, np.eye(4), atol=1e-12)
    with pytest.raises(np.linalg.LinAlgError):
        inverse4(np.zeros((4, 4)))
