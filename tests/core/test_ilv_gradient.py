"""The records' translational irradiance gradient (section 2.1.3, eq. 6; Ward & Heckbert 1992).

Scene: a floor (z = 0) under a uniform sky W = 1, and a black half-plane occluder at height H = 1
whose edge runs through the origin, rotated by 30 degrees about Z; the occluder lies on the +nu side
(nu the edge's unit normal in the floor plane). Gather rays see 1 (sky) or 0 (occluder), nothing
bounces (diffuse_bounces = 1, no lights), so at signed distance s = x . nu from the edge

    E(s) = pi W (1 - F_occ),   F_occ = (1 + s / sqrt(s^2 + H^2)) / 2     (form factor of a half-plane)
    dE/ds = -pi W H^2 / (2 (s^2 + H^2)^(3/2)).
"""
import numpy as np
import pytest

from core_util import build, quad, surface_below
from ilv_engine.ilv import ILVCache, ILVSettings
from ilv_engine.ilv.records import luminance_gradient, translational_gradient
from ilv_engine.scene import SceneModel
from ilv_engine.settings import RenderSettings

H = 1.0
ANGLE = np.radians(30.0)
NU = np.array([np.cos(ANGLE), np.sin(ANGLE), 0.0])
TAU = np.array([-np.sin(ANGLE), np.cos(ANGLE), 0.0])
LUM = np.array([0.2126, 0.7152, 0.0722])


def E_exact(s):
    return np.pi / 2 * (1 - s / np.sqrt(s * s + H * H))


def dE_exact(s):
    return -np.pi / 2 * H * H / (s * s + H * H) ** 1.5


@pytest.fixture(scope="module")
def cache():
    sc = SceneModel()
    sc.world = np.array([1.0, 1.0, 1.0], np.float32)
    floor = sc.materials.add("floor", base_color=(0.5, 0.5, 0.5), specular=0.0)
    black = sc.materials.add("occluder", base_color=(0.0, 0.0, 0.0), specular=0.0)
    sc.add_mesh(quad((0, 0, 0), (40, 0, 0), (0, 40, 0)), floor, name="Floor")
    # the half-plane, 30 wide along nu and 60 along the edge: beyond it less than 0.2 % of the sky
    sc.add_mesh(quad(NU * 15 + [0, 0, H], NU * 15, TAU * 30), black, name="Occluder")
    ctx = build(sc)
    return ILVCache(ctx, RenderSettings(diffuse_bounces=1, threads=1), ILVSettings(gather_m=32, gather_n=64))


def test_irradiance_of_the_scene(cache):
    """The set-up itself: records' E against the closed form (2048 stratified cells: < 0.5 % noise)."""
    s_vals = np.array([-2.0, -0.8, 0.0, 0.5, 1.5])
    pts = s_vals[:, None] * NU + 0.3 * TAU
    ids = cache.create(surface_below(cache.ctx, pts), np.random.default_rng(0))
    e = cache.records.irradiance[ids] @ LUM
    np.testing.assert_allclose(e, E_exact(s_vals), rtol=0.01, atol=0.005)


@pytest.mark.parametrize("axis_name,axis", [("x", np.array([1.0, 0, 0])), ("y", np.array([0, 1.0, 0]))])
def test_gradient_against_finite_differences(cache, axis_name, axis):
    """Record gradient along a world axis vs (E(x + h) - E(x - h)) / 2h at 0.8 from the edge, h = 0.1.

    Noise: each E has a standard deviation of about 0.005 (stratified cells, measured over seeds), so
    one central difference has about 0.035 and the mean of K = 24 pairs about 0.007, i.e. 1-2 % of
    the gradient (0.65 along x, 0.37 along y); the bound is 4 standard errors estimated from the sample
    itself. The central difference's own error, E''' h^2 / 6, is taken from the closed form (< 1 %), and
    the gradient model (constant cell radiance, boundaries moving with the nearer surface) is allowed
    another 3 %.
    """
    x0 = -0.8 * NU + 0.2 * TAU
    h, K = 0.1, 24
    pts = np.concatenate([np.array([x0 - h * axis, x0, x0 + h * axis]) for _ in range(K)])
    ids = cache.create(surface_below(cache.ctx, pts), np.random.default_rng(7))
    e = (cache.records.irradiance[ids] @ LUM).reshape(K, 3)
    g = luminance_gradient(cache.records.gradient[ids]).reshape(K, 3, 3)[:, 1]  # (K, xyz) at x0
    fd = (e[:, 2] - e[:, 0]) / (2 * h)
    fd_mean, fd_se = fd.mean(), fd.std(ddof=1) / np.sqrt(K)
    g_axis = g @ axis
    s0 = x0 @ NU
    exact = dE_exact(s0) * (NU @ axis)
    fd_exact = (E_exact(s0 + h * (NU @ axis)) - E_exact(s0 - h * (NU @ axis))) / (2 * h)
    assert fd_se < 0.03 * abs(exact), f"finite differences too noisy: se {fd_se:.4f}"
    tol = 4 * fd_se + abs(fd_exact - exact) + 0.03 * abs(exact)
    assert abs(g_axis.mean() - fd_mean) <= tol, (
        f"gradient along {axis_name}: record {g_axis.mean():.4f} (sd {g_axis.std():.4f}), "
        f"finite difference {fd_mean:.4f} +- {fd_se:.4f}, closed form {exact:.4f}")
    # the finite differences themselves agree with the closed form (checks the scene, not the gradient)
    assert abs(fd_mean - fd_exact) <= 4 * fd_se + 0.01 * abs(fd_exact)
    # the record's gradient is far less noisy than the differences and close to the closed form
    np.testing.assert_allclose(g_axis.mean(), exact, rtol=0.03)
    # no component off the floor plane (the gather cells only move in the tangent plane)
    np.testing.assert_allclose(g[:, 2], 0.0, atol=1e-6)


def test_gradient_direction_is_across_the_edge(cache):
    """Along the edge E is constant: the gradient points along -nu (darker towards the occluder).

    Per record the gradient scatters by a few % (cells straddling the edge's image); the mean of 8
    records per distance is compared with the closed form within 5 % (measured: 1-3 % low, the
    constant-radiance-per-cell model, largest where the edge is seen low over the horizon).
    """
    s_vals = (-1.5, -0.8, -0.4)
    t_vals = np.linspace(-2.0, 2.0, 8)
    pts = np.array([s * NU + t * TAU for s in s_vals for t in t_vals])
    ids = cache.create(surface_below(cache.ctx, pts), np.random.default_rng(3))
    g = luminance_gradient(cache.records.gradient[ids])
    along_nu = (g @ NU).reshape(len(s_vals), len(t_vals))
    along_tau = g @ TAU
    assert (along_nu < 0).all()
    np.testing.assert_allclose(along_tau, 0.0, atol=0.05 * np.abs(along_nu).max())
    np.testing.assert_allclose(along_nu.mean(axis=1), dE_exact(np.array(s_vals)), rtol=0.05)


# -- translational_gradient on synthetic cells ---------------------------------------------------
M, N = 8, 16
T_AXIS = np.array([[1.0, 0.0, 0.0]])
B_AXIS = np.array([[0.0, 1.0, 0.0]])
PHI = 2 * np.pi * (np.arange(N) + 0.5) / N   # cell centres' azimuth, as the gather lays them out


def grad_of(L, R):
    return translational_gradient(L[None].astype(np.float64), R[None].astype(np.float64), M, N, T_AXIS, B_AXIS)[0]


def test_uniform_radiance_has_no_gradient():
    rng = np.random.default_rng(0)
    L = np.full((M, N, 3), 0.7)
    R = rng.uniform(0.5, 5.0, (M, N))
    R[rng.random((M, N)) < 0.3] = np.inf
    np.testing.assert_array_equal(grad_of(L, R), 0.0)


def test_symmetric_ring_step_has_no_gradient():
    """Bright below zenith ring J, dark above, the same in every azimuth: zero by symmetry."""
    L = np.zeros((M, N, 3))
    L[5:] = 1.0
    g = grad_of(L, np.ones((M, N)))
    np.testing.assert_allclose(g, 0.0, atol=1e-12)


@pytest.mark.parametrize("side,axis,other", [("t", 0, 1), ("b", 1, 0)])
def test_low_bright_wall_on_one_side(side, axis, other):
    """Cells near the horizon (rings j >= J) bright on the +t (or +b) half, everything else dark; R = 1.

    By hand: a bright wall low on the +t side. Moving towards it raises its top edge (the zenith
    boundary j = J, where L jumps from 0 above to 1 below, sin(theta_J) cos^2(theta_J) L / R > 0 per
    azimuth, all on the +t half, sum of u_k along +t) and widens it (the azimuth boundaries at
    phi = -90 and +90 degrees: L_k - L_{k-1} = +1 with v = +t, and -1 with v = -t): both terms push
    the gradient along +t. The b component cancels between +b and -b azimuths, and nothing is along
    the normal. Doubling L doubles the gradient; doubling R halves it.
    """
    J = 5
    u = np.cos(PHI) if side == "t" else np.sin(PHI)
    L = np.zeros((M, N, 3))
    L[J:, u > 0] = (1.0, 2.0, 0.5)
    R = np.ones((M, N))
    g = grad_of(L, R)
    assert (g[:, axis] > 0).all()
    np.testing.assert_allclose(g[:, other], 0.0, atol=1e-12)
    np.testing.assert_allclose(g[:, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(g[:, axis] / g[0, axis], [1.0, 2.0, 0.5], rtol=1e-12)  # per channel, linear in L
    np.testing.assert_allclose(grad_of(2 * L, R), 2 * g, rtol=1e-12)
    np.testing.assert_allclose(grad_of(L, 2 * R), g / 2, rtol=1e-12)
    # the same wall on the other side reverses the gradient
    L2 = np.zeros((M, N, 3))
    L2[J:, u < 0] = (1.0, 2.0, 0.5)
    np.testing.assert_allclose(grad_of(L2, R), -g, rtol=1e-9, atol=1e-12)
    # a dark surface in front of a bright sky (R = inf behind): the boundaries move with the nearer
    # surface, so the gradient is the same as with R = 1 everywhere
    R3 = np.where(L[..., 0] > 0, 1.0, np.inf)
    np.testing.assert_allclose(grad_of(L, R3), g, rtol=1e-12)
