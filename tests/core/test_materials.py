"""The reduced BSDFs: Lambert, GGX mixture, Fresnel, delta glass and mirror."""
import numpy as np
import pytest

from ilv_engine import materials as bsdf
from ilv_engine.materials import MaterialTable
from ilv_engine.scene import Materials
from oracles import integrator as oracle

# the compiled helper takes scalars (float64 here); vectorized over the tests' arrays
fresnel_dielectric = np.vectorize(bsdf.fresnel_dielectric)

N_UP = np.array([0.0, 0.0, 1.0])


def table(**kw):
    m = Materials()
    m.add("m", **kw)
    return MaterialTable.build(m)


def dirs_at(theta, n):
    return np.tile([np.sin(theta), 0.0, np.cos(theta)], (n, 1))


def uniform_upper(rng, n):
    w = rng.normal(size=(n, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    w[:, 2] = np.abs(w[:, 2])
    return w


def sphere_grid(nc=1200, nphi=480):
    """Midpoint grid over the sphere, uniform in (cos theta, phi): directions and the solid angle per point."""
    c = -1 + (np.arange(nc) + 0.5) * 2 / nc
    phi = (np.arange(nphi) + 0.5) * 2 * np.pi / nphi
    cc, pp = np.meshgrid(c, phi, indexing="ij")
    s = np.sqrt(1 - cc * cc)
    w = np.stack([s * np.cos(pp), s * np.sin(pp), cc], axis=-1).reshape(-1, 3)
    return w, (2 / nc) * (2 * np.pi / nphi)


def stratified_upper(rng, g):
    """Jittered uniform hemisphere directions (cos theta uniform, phi uniform): g*g of them, pdf 1/(2 pi)."""
    j = np.repeat(np.arange(g), g)
    k = np.tile(np.arange(g), g)
    c = (j + rng.random(g * g)) / g
    phi = 2 * np.pi * (k + rng.random(g * g)) / g
    s = np.sqrt(1 - c * c)
    return np.stack([s * np.cos(phi), s * np.sin(phi), c], axis=1)


def test_lambert_evaluate_is_albedo_cos_over_pi():
    base = (0.2, 0.5, 0.8)
    mt = table(base_color=base, specular=0.0, roughness=0.5)
    np.testing.assert_array_equal(mt.kd[0], np.float32(base))
    assert not mt.spec_on[0] and mt.p_spec[0] == 0
    rng = np.random.default_rng(0)
    n = 1000
    wo, wi = uniform_upper(rng, n), uniform_upper(rng, n)
    nn = np.tile(N_UP, (n, 1))
    mat = np.zeros(n, np.int64)
    f = bsdf.evaluate(mt, mat, nn, wo, wi)
    np.testing.assert_allclose(f, np.outer(wi[:, 2] / np.pi, base), rtol=1e-6)
    # below the surface on either side: nothing
    low = wi * [1, 1, -1]
    np.testing.assert_array_equal(bsdf.evaluate(mt, mat, nn, wo, low), 0.0)
    np.testing.assert_array_equal(bsdf.evaluate(mt, mat, nn, wo * [1, 1, -1], wi), 0.0)


def test_lambert_sample_weight_is_albedo():
    base = (0.2, 0.5, 0.8)
    mt = table(base_color=base, specular=0.0)
    rng = np.random.default_rng(1)
    n = 5000
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    wo = nrm + 0.5 * rng.normal(size=(n, 3))
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    flip = np.einsum("ij,ij->i", wo, nrm) < 0
    wo[flip] *= -1
    mat = np.zeros(n, np.int64)
    wi, w, valid = bsdf.sample(mt, mat, nrm.astype(np.float32), wo.astype(np.float32), rng.random(n),
                               rng.random(n).astype(np.float32), rng.random(n).astype(np.float32))
    assert valid.mean() > 0.999
    np.testing.assert_allclose(w[valid], np.tile(np.float32(base), (valid.sum(), 1)), rtol=1e-6)  # f/pdf: float rounding only
    cos = np.einsum("ij,ij->i", wi, nrm)
    assert np.all(cos[valid] > 0)
    np.testing.assert_allclose(bsdf.pdf(mt, mat, nrm, wo, wi)[valid], cos[valid] / np.pi, rtol=1e-4)
    # cosine distributed about the normal: E[cos] = 2/3
    assert abs(cos.mean() - 2 / 3) < 5 * np.sqrt(1 / 18 / n)


MIXTURES = [
    dict(base_color=(0.8, 0.4, 0.2), roughness=0.5, metallic=0.0, specular=0.5),   # plastic
    dict(base_color=(0.8, 0.4, 0.2), roughness=0.3, metallic=0.0, specular=1.0),   # shinier plastic
    dict(base_color=(0.9, 0.6, 0.3), roughness=0.6, metallic=0.5, specular=0.5),   # half metal
    dict(base_color=(1.0, 1.0, 1.0), roughness=0.5, metallic=1.0, specular=0.5),   # white metal
]


@pytest.mark.parametrize("params", MIXTURES)
@pytest.mark.parametrize("theta_o", [0.0, 0.8])
def test_pdf_integrates_to_one_over_the_sphere(params, theta_o):
    mt = table(**params)
    assert mt.spec_on[0]
    w, dw = sphere_grid()
    n = len(w)
    wo = dirs_at(theta_o, 1)[0]
    p = bsdf.pdf(mt, np.zeros(n, np.int64), np.tile(N_UP, (n, 1)), np.tile(wo, (n, 1)), w)
    total = p.sum() * dw
    # The GGX lobe samples half vectors h ~ D(h) cos(h) and reflects wo about them; half vectors
    # with wo.h < 0 give directions under the surface that no pdf value describes (the sample is
    # invalid). That mass, computed here from the GGX D by hand, is what the integral lacks.
    a2 = float(mt.alpha[0]) ** 2
    c = w[:, 2]
    d = a2 / (np.pi * ((a2 - 1) * c * c + 1) ** 2)
    lost = np.sum(np.where((c > 0) & (w @ wo < 0), d * c, 0.0)) * dw
    expected = 1.0 - float(mt.p_spec[0]) * lost
    assert (lost == 0) == (theta_o == 0)
    # midpoint rule on a 1200 x 480 grid for lobes of alpha >= 0.09: better than 0.1 %
    assert abs(total - expected) < 2e-3, (total, expected)
    assert abs(total - 1.0) < 0.02


@pytest.mark.parametrize("params", MIXTURES)
@pytest.mark.parametrize("theta_o", [0.3, 1.0])
def test_sample_eval_pdf_agree(params, theta_o):
    """E[f cos / pdf] from ``sample`` equals the integral of f cos estimated with uniform hemisphere samples."""
    mt = table(**params)
    rng = np.random.default_rng(2)
    g = 300
    n = g * g
    nn = np.tile(N_UP, (n, 1)).astype(np.float32)
    wo = dirs_at(theta_o, n).astype(np.float32)
    mat = np.zeros(n, np.int64)
    # reference: uniform hemisphere (pdf 1/(2 pi)), jittered
    wu = stratified_upper(rng, g).astype(np.float32)
    fu = bsdf.evaluate(mt, mat, nn, wo, wu) * 2 * np.pi
    ref, ref_se = fu.mean(axis=0), fu.std(axis=0) / np.sqrt(n)
    # the sampler, with jittered (u1, u2) as the gather uses
    j, k = np.divmod(np.arange(n), g)
    u1 = ((j + rng.random(n)) / g).astype(np.float32)
    u2 = ((k + rng.random(n)) / g).astype(np.float32)
    wi, w, valid = bsdf.sample(mt, mat, nn, wo, rng.random(n), u1, u2)
    est, est_se = w.mean(axis=0), w.std(axis=0) / np.sqrt(n)
    tol = 5 * np.sqrt(ref_se ** 2 + est_se ** 2)
    assert np.all(np.abs(est - ref) < tol), (est, ref, tol)
    # weights are f cos / pdf of the returned direction
    f = bsdf.evaluate(mt, mat, nn, wo, wi)
    p = bsdf.pdf(mt, mat, nn, wo, wi)
    np.testing.assert_allclose(w[valid], f[valid] / p[valid, None], rtol=1e-4, atol=1e-7)
    assert np.all(wi[valid, 2] > 0)
    np.testing.assert_array_equal(w[~valid], 0)


@pytest.mark.parametrize("theta_o", [0.0, 0.7, 1.3])
def test_white_metal_conserves_energy(theta_o):
    mt = table(base_color=(1, 1, 1), metallic=1.0, roughness=0.5)
    assert not mt.mirror[0] and mt.p_spec[0] == 1.0
    np.testing.assert_array_equal(mt.kd[0], 0.0)
    rng = np.random.default_rng(3)
    n = 60000
    nn = np.tile(N_UP, (n, 1)).astype(np.float32)
    _, w, _ = bsdf.sample(mt, np.zeros(n, np.int64), nn, dirs_at(theta_o, n).astype(np.float32), rng.random(n),
                          rng.random(n).astype(np.float32), rng.random(n).astype(np.float32))
    mean, se = w.mean(axis=0), w.std(axis=0) / np.sqrt(n)
    assert np.all(mean <= 1.0 + 5 * se), mean
    assert np.all(mean > 0.5)  # and most of the energy is kept (no multiple-scattering compensation)
    np.testing.assert_allclose(mean, mean[0], rtol=1e-6)  # white: the same in every channel


def test_fresnel_dielectric():
    f, cos_t = fresnel_dielectric(np.array([1.0]), np.array([1.5]))
    np.testing.assert_allclose(f, 0.04, rtol=1e-9)
    np.testing.assert_allclose(cos_t, 1.0)
    # from inside (eta = 1/1.5), beyond the critical angle asin(1/1.5) = 41.81 deg: total reflection
    crit = np.arcsin(1 / 1.5)
    ang = np.array([crit + 0.01, np.radians(60), np.radians(89)])
    f_in, _ = fresnel_dielectric(np.cos(ang), np.full(3, 1 / 1.5))
    np.testing.assert_array_equal(f_in, 1.0)
    f_below, _ = fresnel_dielectric(np.cos(np.array([crit - 0.05])), np.array([1 / 1.5]))
    assert f_below[0] < 1.0
    f0_in, _ = fresnel_dielectric(np.array([1.0]), np.array([1 / 1.5]))
    np.testing.assert_allclose(f0_in, 0.04, rtol=1e-9)
    # textbook s/p reflectances at 30 and 60 degrees from outside, and Brewster's angle (rp = 0)
    for deg in (30.0, 60.0):
        ti = np.radians(deg)
        tt = np.arcsin(np.sin(ti) / 1.5)
        rs = (np.sin(ti - tt) / np.sin(ti + tt)) ** 2
        rp = (np.tan(ti - tt) / np.tan(ti + tt)) ** 2
        f, ct = fresnel_dielectric(np.array([np.cos(ti)]), np.array([1.5]))
        np.testing.assert_allclose(f, 0.5 * (rs + rp), rtol=1e-9)
        np.testing.assert_allclose(ct, np.cos(tt), rtol=1e-9)
    tb = np.arctan(1.5)
    tt = np.arcsin(np.sin(tb) / 1.5)
    f, _ = fresnel_dielectric(np.array([np.cos(tb)]), np.array([1.5]))
    np.testing.assert_allclose(f, 0.5 * (np.sin(tb - tt) / np.sin(tb + tt)) ** 2, rtol=1e-9)


def glass_table(base=(1.0, 1.0, 1.0)):
    m = Materials()
    m.add("glass", base_color=base, transmission=1.0, ior=1.5, roughness=0.0)
    m.add("mirror", base_color=(0.9, 0.5, 0.2), metallic=1.0, roughness=0.0)
    return MaterialTable.build(m)


@pytest.mark.parametrize("theta", [0.0, 0.3, 0.9, 1.3])
def test_glass_entering_snell_mirror_and_fresnel_fraction(theta):
    mt = glass_table(base=(0.64, 0.81, 1.0))
    assert mt.glass[0] and mt.delta[0] and not mt.mirror[0]
    n = 20000
    rng = np.random.default_rng(4)
    up = np.tile([0.0, 0.0, 1.0], (n, 1)).astype(np.float32)
    d = np.tile([np.sin(theta), 0.0, -np.cos(theta)], (n, 1)).astype(np.float32)  # from above, entering
    u = rng.random(n).astype(np.float32)
    new, tint, refr = bsdf.delta_scatter(mt, np.zeros(n, np.int64), up, up, d, u)
    fr = fresnel_dielectric(np.array([np.cos(theta)]), np.array([1.5]))[0][0]
    # the refracted fraction is 1 - F (binomial standard error)
    assert abs(refr.mean() - (1 - fr)) < 5 * np.sqrt(fr * (1 - fr) / n) + 1e-9
    t = new[refr]
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1, atol=1e-6)
    sin_t = np.sqrt(t[:, 0] ** 2 + t[:, 1] ** 2)
    np.testing.assert_allclose(sin_t, np.sin(theta) / 1.5, atol=1e-6)  # Snell
    assert np.all(t[:, 2] < 0) and np.all(np.abs(t[:, 1]) < 1e-6)      # goes in, stays in the plane
    if theta > 0:
        assert np.all(t[:, 0] > 0)
    np.testing.assert_allclose(tint[refr], np.tile(np.sqrt([0.64, 0.81, 1.0]), (refr.sum(), 1)), rtol=1e-6)
    r = new[~refr]
    if len(r):
        np.testing.assert_allclose(r, np.tile([np.sin(theta), 0, np.cos(theta)], (len(r), 1)), atol=1e-6)
        np.testing.assert_array_equal(tint[~refr], 1.0)


@pytest.mark.parametrize("theta", [0.0, 0.5, 0.72, 0.75, 1.2])
def test_glass_leaving(theta):
    """From inside (the stored normal points out, the ray travels along it): eta = 1/1.5."""
    mt = glass_table()
    n = 20000
    rng = np.random.default_rng(5)
    up = np.tile([0.0, 0.0, 1.0], (n, 1)).astype(np.float32)
    d = np.tile([np.sin(theta), 0.0, np.cos(theta)], (n, 1)).astype(np.float32)
    new, tint, refr = bsdf.delta_scatter(mt, np.zeros(n, np.int64), up, up, d, rng.random(n).astype(np.float32))
    sin_t = 1.5 * np.sin(theta)
    if sin_t >= 1:
        assert not refr.any()  # total internal reflection
    else:
        fr = fresnel_dielectric(np.array([np.cos(theta)]), np.array([1 / 1.5]))[0][0]
        assert abs(refr.mean() - (1 - fr)) < 5 * np.sqrt(fr * (1 - fr) / n) + 1e-9
        t = new[refr]
        np.testing.assert_allclose(np.hypot(t[:, 0], t[:, 1]), sin_t, atol=1e-5)
        assert np.all(t[:, 2] > 0)
    r = new[~refr]
    np.testing.assert_allclose(r, np.tile([np.sin(theta), 0, -np.cos(theta)], (len(r), 1)), atol=1e-6)


def test_mirror_reflects_with_schlick_tint():
    mt = glass_table()
    assert mt.mirror[1] and mt.delta[1] and not mt.glass[1]
    theta = np.array([0.0, 0.5, 1.0, 1.4])
    n = len(theta)
    nrm = np.tile([0.0, 0.0, 1.0], (n, 1)).astype(np.float32)
    d = np.stack([np.sin(theta), np.zeros(n), -np.cos(theta)], axis=1).astype(np.float32)
    for sign in (1, -1):  # either stored orientation: a mirror is two-sided
        new, tint, refr = bsdf.delta_scatter(mt, np.ones(n, np.int64), sign * nrm, sign * nrm, d,
                                             np.full(n, 0.99, np.float32))
        assert not refr.any()
        np.testing.assert_allclose(new, d * [1, 1, -1], atol=1e-6)
        c = np.array([0.9, 0.5, 0.2])
        schlick = c + (1 - c) * (1 - np.cos(theta))[:, None] ** 5
        np.testing.assert_allclose(tint, schlick, rtol=1e-5)


def test_material_table_build():
    m = Materials()
    m.add("lambert", base_color=(0.3, 0.6, 0.9), specular=0.0, roughness=0.4)
    m.add("plastic", base_color=(0.3, 0.6, 0.9), specular=0.5, ior=1.5)
    m.add("metal", base_color=(0.9, 0.6, 0.3), metallic=1.0, roughness=0.4)
    m.add("lamp", base_color=(0, 0, 0), emission=(2.0, 3.0, 4.0), specular=0.0)
    mt = MaterialTable.build(m)
    np.testing.assert_array_equal(mt.kd[0], np.float32([0.3, 0.6, 0.9]))  # specular level 0: exactly the base
    np.testing.assert_array_equal(mt.f0[0], 0.0)
    assert not mt.spec_on[0]
    np.testing.assert_allclose(mt.f0[1], 0.04, rtol=1e-6)           # ((1.5-1)/(1.5+1))^2 * 2 * 0.5
    np.testing.assert_allclose(mt.kd[1], np.multiply([0.3, 0.6, 0.9], 0.96), rtol=1e-6)
    assert mt.spec_on[1] and 0.1 <= mt.p_spec[1] <= 0.9
    np.testing.assert_allclose(mt.kd[2], 0.0)
    np.testing.assert_allclose(mt.f0[2], [0.9, 0.6, 0.3], rtol=1e-6)
    np.testing.assert_allclose(mt.alpha[:3], [0.16, 0.25, 0.16], rtol=1e-6)  # roughness^2
    np.testing.assert_array_equal(mt.emission[3], np.float32([2, 3, 4]))
    assert not mt.delta.any()
    # an empty material list still gives a usable table
    assert len(MaterialTable.build(Materials()).kd) == 1


def test_delta_scatter_matches_its_oracle():
    """Glass (entering, leaving, total internal reflection) and mirrors on either stored side, with
    shading normals off the geometric ones: the compiled form against the numpy oracle."""
    mt = glass_table(base=(0.64, 0.81, 0.25))
    rng = np.random.default_rng(8)
    n = 20000

    def unit(x):
        return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)

    ng = unit(rng.normal(size=(n, 3)))
    ns = unit(ng + 0.2 * rng.normal(size=(n, 3)))
    d = unit(rng.normal(size=(n, 3)))
    u, mat = rng.random(n), rng.integers(0, 2, n)
    a_dir, a_tint, a_refr = oracle.delta_scatter(mt, mat, ng, ns, d, u)
    b_dir, b_tint, b_refr = bsdf.delta_scatter(mt, mat, ng, ns, d, u)
    assert b_dir.dtype == b_tint.dtype == np.float32 and b_refr.dtype == bool
    glass = mat == 0
    assert 0.3 < b_refr[glass].mean() < 0.9 and not b_refr[~glass].any()  # glass refracts (TIR: not all); mirrors never
    np.testing.assert_array_equal(a_refr, b_refr)
    np.testing.assert_allclose(b_dir, a_dir, atol=1e-6)
    np.testing.assert_allclose(b_tint, a_tint, rtol=1e-6, atol=1e-7)

