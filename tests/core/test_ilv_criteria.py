"""Validity criteria and weights (paper section 4.2) against hand computations.

    w_B     = (1 - |AB| / r_B) * 1 / (1 + |AB| |grad E_B| / E_B) * (cos(N_A, N_B) - S_curv) / (1 - S_curv)
    w_sigma = (cos(omega, sigma) - S_dir) / (1 - S_dir)
"""
import numpy as np
import pytest

from ilv_engine.ilv.criteria import Criteria, directional_weight, spatial_weight

Z = (0.0, 0.0, 1.0)


def w_b(crit, a, na, b=(0, 0, 0), nb=Z, r=1.0, grad=0.0, e=1.0):
    """One pair through the batched function."""
    arr = lambda v: np.asarray(v, np.float64).reshape(1, 3)  # noqa: E731
    out = spatial_weight(crit, arr(a), arr(na), arr(b), arr(nb), np.array([r]), np.array([r]), np.array([grad]),
                         np.array([e]))
    assert out.shape == (1,)
    return float(out[0])


def tilt_y(cos):
    """A unit normal at angle arccos(cos) from +Z, tilted towards +Y (so A on the X axis stays in front)."""
    return (0.0, np.sqrt(1 - cos * cos), cos)


@pytest.mark.parametrize("a,na,r,grad,e,expected", [
    # (1 - 0.5) * 1 * 1
    ((0.5, 0, 0), Z, 1.0, 0.0, 1.0, 0.5),
    # (1 - 0.25 / 2) * 1
    ((0, 0.25, 0), Z, 2.0, 0.0, 3.0, 0.875),
    # change = 0.5 * 0.4 / 1 = 0.2: 0.5 / 1.2
    ((0.5, 0, 0), Z, 1.0, 0.4, 1.0, 0.5 / 1.2),
    # change = 0.3 * 2 / 4 = 0.15: (1 - 0.3 / 0.6) / 1.15
    ((0, -0.3, 0), Z, 0.6, 2.0, 4.0, 0.5 / 1.15),
    # cos(N_A, N_B) = 0.95: factor (0.95 - 0.9) / 0.1 = 0.5; distance 0.2 of 1: 0.8 * 0.5
    ((0.2, 0, 0), tilt_y(0.95), 1.0, 0.0, 1.0, 0.4),
    # all three: distance 0.6 of 1.5 (0.6), change 0.6 * 0.5 / 2 = 0.15, cos 0.98 (0.8)
    ((0.6, 0, 0), tilt_y(0.98), 1.5, 0.5, 2.0, 0.6 / 1.15 * 0.8),
    # A = B: w = 1
    ((0, 0, 0), Z, 0.1, 5.0, 1.0, 1.0),
])
def test_spatial_weight_hand_cases(a, na, r, grad, e, expected):
    assert w_b(Criteria(), a, na, r=r, grad=grad, e=e) == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_spatial_weight_other_thresholds():
    crit = Criteria(irradiance_change=2.0, s_curv=0.5)
    # distance 0.5 of 1 (0.5), change 0.5 * 2 / 1 = 1 (1/2, allowed below 2), cos 0.75: (0.75 - 0.5) / 0.5 = 0.5
    assert w_b(crit, (0.5, 0, 0), tilt_y(0.75), grad=2.0) == pytest.approx(0.125, rel=1e-12)
    # the default S_curv = 0.9 rejects cos 0.75, the default I_B = 0.5 rejects change 1
    assert w_b(Criteria(), (0.5, 0, 0), tilt_y(0.75)) == 0.0
    assert w_b(Criteria(), (0.5, 0, 0), Z, grad=2.0) == 0.0


def test_spatial_weight_zero_outside_radius():
    crit = Criteria()
    assert w_b(crit, (1.0, 0, 0), Z, r=1.0) == 0.0        # |AB| = r_B
    assert w_b(crit, (0, 1.5, 0), Z, r=1.0) == 0.0        # beyond
    assert w_b(crit, (0.999, 0, 0), Z, r=1.0) == pytest.approx(0.001, rel=1e-9)
    # a different B position: the distance is |A - B|
    assert w_b(crit, (3.0, 2.0, 1.0), Z, b=(3.0, 2.4, 1.0), r=0.5) == pytest.approx(0.2, rel=1e-9)
    assert w_b(crit, (3.0, 2.0, 1.0), Z, b=(3.0, 2.6, 1.0), r=0.5) == 0.0


def test_spatial_weight_zero_at_curvature_threshold():
    crit = Criteria()
    na = (np.sqrt(1 - 0.81), 0.0, 0.9)  # cos(N_A, N_B) = 0.9 exactly
    assert float(np.dot(na, Z)) == 0.9
    assert w_b(crit, (0, 0.1, 0), na) == 0.0
    assert w_b(crit, (0, 0.1, 0), tilt_y(0.85)) == 0.0
    assert w_b(crit, (0, 0.1, 0), (0, 0, -1)) == 0.0       # opposite normals
    assert w_b(crit, (0, 0.1, 0), tilt_y(0.91)) == pytest.approx(0.9 * 0.1, rel=1e-6)


def test_spatial_weight_zero_when_change_exceeds_threshold():
    crit = Criteria()
    # change 0.5 * 1.2 / 1 = 0.6 > I_B = 0.5; the bare formula would give 0.5 / 1.6 > 0
    assert w_b(crit, (0.5, 0, 0), Z, grad=1.2) == 0.0
    # exactly at the threshold: change 0.5 * 1 / 1 = 0.5 is not below I_B
    assert w_b(crit, (0.5, 0, 0), Z, grad=1.0) == 0.0
    assert w_b(crit, (0.5, 0, 0), Z, grad=0.98) == pytest.approx(0.5 / 1.49, rel=1e-9)
    # the change is relative to E_B: the same gradient on a 10x brighter record is fine
    assert w_b(crit, (0.5, 0, 0), Z, grad=1.2, e=10.0) == pytest.approx(0.5 / 1.06, rel=1e-9)
    # E_B = 0 with a gradient: infinite relative change
    assert w_b(crit, (0.5, 0, 0), Z, grad=0.1, e=0.0) == 0.0


def test_spatial_weight_zero_behind_tangent_plane():
    crit = Criteria()
    assert w_b(crit, (0.3, 0, -0.2), Z) == 0.0
    assert w_b(crit, (0, 0, -0.5), Z) == 0.0
    # the same offsets in front of B are fine
    d = np.sqrt(0.3 ** 2 + 0.2 ** 2)
    assert w_b(crit, (0.3, 0, 0.2), Z) == pytest.approx(1 - d, rel=1e-9)
    # B's tangent plane is given by B's normal: rotate the whole configuration
    nb = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    assert w_b(crit, -0.3 * nb, nb, nb=nb) == 0.0
    assert w_b(crit, 0.3 * nb, nb, nb=nb) == pytest.approx(0.7, rel=1e-9)
    # within the front tolerance (5 % of r_B): allowed
    assert w_b(crit, (0.4, 0, -0.01), Z) > 0.0


def test_spatial_weight_batched_against_formula():
    """Random pairs: where every criterion holds the formula, else 0, and always within [0, 1]."""
    rng = np.random.default_rng(21)
    n = 20000
    crit = Criteria()
    b = rng.uniform(-1, 1, (n, 3))
    nb = rng.normal(size=(n, 3))
    nb /= np.linalg.norm(nb, axis=1, keepdims=True)
    na = nb + rng.normal(scale=0.3, size=(n, 3))
    na /= np.linalg.norm(na, axis=1, keepdims=True)
    a = b + rng.normal(scale=0.4, size=(n, 3))
    r = rng.uniform(0.05, 1.0, n)
    grad = rng.exponential(0.5, n)
    e = rng.exponential(1.0, n)
    w = spatial_weight(crit, a, na, b, nb, r, r, grad, e)
    assert w.shape == (n,)
    assert np.isfinite(w).all() and (w >= 0).all() and (w <= 1).all()
    dist = np.linalg.norm(a - b, axis=1)
    cos = np.sum(na * nb, axis=1)
    change = dist * grad / e
    front = np.sum((a - b) * (na + nb) / 2, axis=1) >= -crit.front_tolerance * r
    ok = (dist < r) & (cos > crit.s_curv) & (change < crit.irradiance_change) & front
    formula = (1 - dist / r) / (1 + change) * (cos - crit.s_curv) / (1 - crit.s_curv)
    assert ok.sum() > 500 and (~ok).sum() > 500
    np.testing.assert_allclose(w[ok], formula[ok], rtol=1e-9)
    np.testing.assert_array_equal(w[~ok], 0.0)


@pytest.mark.parametrize("s_dir", [0.95, 0.5])
def test_directional_weight(s_dir):
    crit = Criteria(s_dir=s_dir)
    cosines = np.array([1.0, 0.99, 0.97, s_dir + 1e-6, s_dir, s_dir - 1e-6, 0.3, 0.0, -1.0])
    sin = np.sqrt(1 - cosines ** 2)
    omega = np.tile([0.0, 0.0, 1.0], (len(cosines), 1))
    sigma = np.stack([sin, np.zeros_like(sin), cosines], axis=1)
    w = directional_weight(crit, omega, sigma)
    expected = np.where(cosines > s_dir, (cosines - s_dir) / (1 - s_dir), 0.0)
    np.testing.assert_allclose(w, expected, rtol=1e-9, atol=1e-12)
    assert w[0] == 1.0
    assert w[cosines <= s_dir].max() == 0.0
    assert (w >= 0).all() and (w <= 1).all()
    # symmetric in its arguments and rotation invariant
    rot = np.linalg.qr(np.random.default_rng(2).normal(size=(3, 3)))[0]
    np.testing.assert_allclose(directional_weight(crit, sigma @ rot.T, omega @ rot.T), w, rtol=1e-9, atol=1e-12)


def test_global_weight_in_unit_interval():
    """w = w_B * w_sigma (4.2.3): 0 <= w <= 1 for random glossy pairs."""
    rng = np.random.default_rng(22)
    n = 5000
    crit = Criteria()
    b = np.zeros((n, 3))
    nb = np.tile(Z, (n, 1))
    a = rng.uniform(-0.5, 0.5, (n, 3)) * [1, 1, 0.05]
    na = np.tile(Z, (n, 1))
    w1 = spatial_weight(crit, a, na, b, nb, np.full(n, 0.6), np.full(n, 0.6), rng.exponential(0.3, n), np.ones(n))
    om = rng.normal(size=(n, 3)) * [0.2, 0.2, 1]
    sg = rng.normal(size=(n, 3)) * [0.2, 0.2, 1]
    om /= np.linalg.norm(om, axis=1, keepdims=True)
    sg /= np.linalg.norm(sg, axis=1, keepdims=True)
    w2 = directional_weight(crit, om, sg)
    w = w1 * w2
    assert (w >= 0).all() and (w <= 1).all()
    assert (w > 0).sum() > 100 and (w == 0).sum() > 100
