"""Interpolation of hand-made records through ``ILVCache.lookup`` (paper sections 4.2-4.4).

Records go in with ``cache.insert(fields)``; lookups take hand-made ``Surface`` batches. The
expected values are brute force over every record with the criteria's formula.
"""
import dataclasses

import numpy as np

from ilv_engine import materials as bsdf
import pytest

from core_util import build, quad
from ilv_engine.ilv import ILVCache, ILVSettings
from ilv_engine.ilv.criteria import Criteria, directional_weight, spatial_weight
from ilv_engine.integrator import Surface
from ilv_engine.scene import SceneModel
from ilv_engine.settings import RenderSettings

LUM = np.array([0.2126, 0.7152, 0.0722])


@pytest.fixture(scope="module")
def ctx():
    sc = SceneModel()
    sc.materials.add("diffuse", base_color=(0.6, 0.5, 0.4), specular=0.0)                # 0
    sc.materials.add("glossy", base_color=(0.5, 0.5, 0.5), roughness=0.3, specular=0.5)  # 1
    sc.materials.add("metal", base_color=(0.9, 0.6, 0.3), roughness=0.4, metallic=1.0)   # 2
    sc.add_mesh(quad((0, 0, 0), (2, 0, 0), (0, 2, 0)), 0)
    c = build(sc)
    assert not c.materials.spec_on[0] and c.materials.spec_on[1] and c.materials.spec_on[2]
    return c


DIFFUSE, GLOSSY, METAL = 0, 1, 2


def make_cache(ctx, **kw):
    return ILVCache(ctx, RenderSettings(threads=1), ILVSettings(**kw))


def fields(position, radius, material=DIFFUSE, normal=(0, 0, 1), sigma=(0, 0, 1), irradiance=(1, 1, 1),
           gradient=None, caustic=(0, 0, 0), light_vector=(0, 0, 1), glossy_magnitude=(0, 0, 0)):
    p = np.asarray(position, np.float32).reshape(-1, 3)
    n = len(p)

    def rows(v, shape):
        return np.broadcast_to(np.asarray(v, np.float32), (n,) + shape).copy()

    return {
        "position": p, "normal": rows(normal, (3,)), "sigma": rows(sigma, (3,)),
        "light_vector": rows(light_vector, (3,)), "irradiance": rows(irradiance, (3,)),
        "gradient": rows(np.zeros((3, 3)) if gradient is None else gradient, (3, 3)),
        "caustic": rows(caustic, (3,)), "glossy_magnitude": rows(glossy_magnitude, (3,)),
        "d_avg": rows(radius, ()), "radius": rows(radius, ()), "curvature": np.zeros(n, np.float32),
        "material": rows(material, ()).astype(np.int32), "created": np.zeros(n, np.int32),
        "uses": np.zeros(n, np.int32),
    }


def surface(p, mat=DIFFUSE, normal=(0, 0, 1), wo=(0, 0, 1)):
    p = np.asarray(p, np.float32).reshape(-1, 3)
    n = len(p)
    nrm = np.broadcast_to(np.asarray(normal, np.float32), (n, 3)).copy()
    w = np.asarray(wo, np.float64)
    w = np.broadcast_to(w / np.linalg.norm(w, axis=-1, keepdims=True), (n, 3)).astype(np.float32)
    return Surface(p, nrm, nrm.copy(), nrm.copy(), nrm.copy(), np.broadcast_to(np.int32(mat), (n,)).copy(), w,
                   np.zeros(n, np.int32))


def brute_weights(cache, s):
    """(n, R) spatial weights of every record at every query point."""
    rec = cache.records
    n, m = len(s.p), len(rec)
    q, r = np.repeat(np.arange(n), m), np.tile(np.arange(m), n)
    grad = np.linalg.norm(np.einsum("c,kcx->kx", LUM.astype(np.float32), rec.gradient[r]), axis=1)
    w = spatial_weight(cache.settings.criteria, s.p[q], s.ns[q], rec.position[r], rec.normal[r], rec.radius[r],
                       rec.d_avg[r], grad, rec.irradiance[r] @ LUM.astype(np.float32))
    return w.reshape(n, m)


def plane_points(rng, n, half):
    return np.c_[rng.uniform(-half, half, (n, 2)), np.zeros(n)]


E0 = np.array([2.0, 3.0, 4.0])
G = np.array([[0.3, -0.2, 0.1], [0.5, 0.1, -0.3], [-0.2, 0.4, 0.2]])  # rows RGB, columns x, y, z


def linear_records(rng, n=300):
    pos = plane_points(rng, n, 1.0)
    return pos, fields(pos, 0.35, irradiance=pos @ G.T + E0, gradient=G)


def test_constant_field_reproduced(ctx):
    rng = np.random.default_rng(31)
    cache = make_cache(ctx)
    pos = plane_points(rng, 200, 1.0)
    radius = rng.uniform(0.1, 0.4, len(pos))
    cache.insert(fields(pos, radius, irradiance=(1.5, 0.7, 0.2), caustic=(0.1, 0.2, 0.3)))
    assert len(cache) == 200
    s = surface(plane_points(rng, 500, 1.1))
    look = cache.lookup(s)
    hit = look.count > 0
    assert hit.sum() > 400
    np.testing.assert_allclose(look.irradiance[hit], np.broadcast_to([1.5, 0.7, 0.2], (hit.sum(), 3)), rtol=1e-6)
    np.testing.assert_allclose(look.caustic[hit], np.broadcast_to([0.1, 0.2, 0.3], (hit.sum(), 3)), rtol=1e-6)
    # the diffuse indirect radiance: kd / pi E
    lind, lcaus = cache.radiance(s, look)
    kd = ctx.materials.kd[DIFFUSE]
    np.testing.assert_allclose(lind[hit], np.broadcast_to(kd / np.pi * [1.5, 0.7, 0.2], (hit.sum(), 3)), rtol=1e-5)
    np.testing.assert_allclose(lcaus[hit], np.broadcast_to(kd / np.pi * [0.1, 0.2, 0.3], (hit.sum(), 3)), rtol=1e-5)


def test_linear_field_reproduced_with_gradients(ctx):
    rng = np.random.default_rng(32)
    cache = make_cache(ctx)
    _, f = linear_records(rng)
    cache.insert(f)
    q = plane_points(rng, 600, 0.9)
    look = cache.lookup(surface(q))
    assert (look.count >= 2).mean() > 0.9
    hit = look.count > 0
    np.testing.assert_allclose(look.irradiance[hit], q[hit] @ G.T + E0, rtol=2e-6)


def test_linear_field_without_gradients_is_the_weighted_mean(ctx):
    rng = np.random.default_rng(32)
    cache = make_cache(ctx, use_gradient=False)
    pos, f = linear_records(rng)
    cache.insert(f)
    q = plane_points(rng, 600, 0.9)
    s = surface(q)
    look = cache.lookup(s)
    hit = look.count > 0
    w = brute_weights(cache, s)
    mean = (w @ f["irradiance"].astype(np.float64)) / np.maximum(w.sum(axis=1, keepdims=True), 1e-300)
    np.testing.assert_allclose(look.irradiance[hit], mean[hit], rtol=1e-5)
    err = np.abs(look.irradiance[hit] - (q[hit] @ G.T + E0))
    assert err.max() > 0.05 and err.mean() > 5e-3, "without gradients a linear field is smoothed, not reproduced"


def test_count_and_weight_against_brute_force(ctx):
    """Lookup.count: valid records; Lookup.weight: their mean weight W (section 4.4); 0 without records."""
    rng = np.random.default_rng(33)
    cache = make_cache(ctx)
    pos = plane_points(rng, 150, 1.0)
    radius = rng.uniform(0.05, 0.5, len(pos))
    # some records tilted (curvature criterion), some steep gradients (change criterion), some behind
    normal = np.tile([0.0, 0.0, 1.0], (len(pos), 1))
    normal[:30] = [0.0, np.sin(0.4), np.cos(0.4)]
    grad = np.zeros((len(pos), 3, 3))
    grad[30:60, :, 0] = 6.0
    pos[60:80, 2] = 0.2  # records above the plane: query points lie behind them
    f = fields(pos, radius, irradiance=(1.0, 1.0, 1.0), gradient=grad)
    f["normal"] = normal.astype(np.float32)
    cache.insert(f)
    q = np.concatenate([plane_points(rng, 400, 1.0), [[1.9, 1.9, 0.0], [-1.9, 1.8, 0.0], [0.0, -1.95, 0.0]]])
    s = surface(q)
    look = cache.lookup(s)
    w = brute_weights(cache, s)
    valid = w > 0
    np.testing.assert_array_equal(look.count, valid.sum(axis=1))
    expected_w = np.where(valid.any(axis=1), w.sum(axis=1) / np.maximum(valid.sum(axis=1), 1), 0.0)
    np.testing.assert_allclose(look.weight, expected_w, rtol=1e-6, atol=1e-12)
    assert (look.weight > 0).sum() > 300 and ((look.weight > 0) <= (look.weight <= 1)).all()
    # the criteria did reject records that contain the point
    inside = np.linalg.norm(q[:, None, :] - pos[None], axis=2) < radius[None]
    assert (inside & ~valid).sum() > 100
    # far points: nothing
    for i in (-3, -2, -1):
        assert look.count[i] == 0 and look.weight[i] == 0.0
        np.testing.assert_array_equal(look.irradiance[i], 0.0)
    cov = cache.covered(s, look)
    np.testing.assert_array_equal(cov, look.count >= cache.settings.criteria.min_records)
    assert not cov[-3:].any()
    # lookups count their uses
    np.testing.assert_array_equal(cache.records.uses, valid.sum(axis=0))


def test_empty_cache_lookup(ctx):
    cache = make_cache(ctx)
    s = surface(plane_points(np.random.default_rng(0), 10, 1.0), mat=GLOSSY, wo=(0.2, 0.1, 1.0))
    look = cache.lookup(s)
    np.testing.assert_array_equal(look.count, 0)
    np.testing.assert_array_equal(look.glossy_count, 0)
    np.testing.assert_array_equal(look.weight, 0.0)
    assert not cache.covered(s, look).any()


def random_cone(rng, n, axis, max_angle):
    """Directions within max_angle of axis, uniform in solid angle."""
    axis = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    cos = rng.uniform(np.cos(max_angle), 1.0, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    sin = np.sqrt(1 - cos ** 2)
    t = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
    t /= np.linalg.norm(t)
    b = np.cross(axis, t)
    return (sin * np.cos(phi))[:, None] * t + (sin * np.sin(phi))[:, None] * b + cos[:, None] * axis


def glossy_setup(ctx, s_dir, seed):
    """800 records near the origin, a quarter each diffuse and metal, half glossy, sigma in a 35 degree cone."""
    rng = np.random.default_rng(seed)
    cache = make_cache(ctx, split_threshold=6, criteria=Criteria(s_dir=s_dir))
    axis = np.array([0.2, -0.1, 1.0])
    n = 800
    mats = rng.choice([GLOSSY, GLOSSY, METAL, DIFFUSE], n)
    sigma = random_cone(rng, n, axis, np.radians(35))
    lv = rng.normal(size=(n, 3))
    lv /= np.linalg.norm(lv, axis=1, keepdims=True)
    mg = rng.uniform(0.1, 2.0, (n, 3))
    pos = np.c_[rng.uniform(-0.1, 0.1, (n, 2)), np.zeros(n)]
    radius = rng.uniform(0.2, 0.4, n)
    f = fields(pos, radius, irradiance=(1.0, 1.0, 1.0))
    f.update(material=mats.astype(np.int32), sigma=sigma.astype(np.float32), light_vector=lv.astype(np.float32),
             glossy_magnitude=mg.astype(np.float32))
    for a, b in ((0, 5), (5, 100), (100, 420), (420, 800)):  # batches: faces split between them
        cache.insert({k: v[a:b] for k, v in f.items()})
    return cache, rng, axis, mats, sigma, lv, mg


def glossy_queries(rng, axis, m, qmat):
    omega = random_cone(rng, m, axis, np.radians(25))
    q = np.c_[rng.uniform(-0.08, 0.08, (m, 2)), np.zeros(m)]
    s = Surface(q.astype(np.float32), *(np.tile(np.float32([0, 0, 1]), (m, 1)) for _ in range(4)),
                np.asarray(qmat, np.int32), omega.astype(np.float32), np.zeros(m, np.int32))
    return s, omega


@pytest.mark.parametrize("s_dir", [0.95, 0.995])
def test_glossy_lookup_uses_valid_records_of_its_material(ctx, s_dir):
    """A glossy lookup for direction omega (4.2.2-4.2.3) uses exactly the glossy records of its material with
    w_B * w_sigma > 0; the glossy radiance is the normalized weighted mean of what each record's light
    vector gives at its own normal and direction, M_i f_i(D_i -> sigma_i) cos.

    Brute force over every record; the icosahedron (split several times between the batches) only
    narrows the search, it must neither lose a valid record nor let through an invalid one.
    """
    cache, rng, axis, mats, sigma, lv, mg = glossy_setup(ctx, s_dir, 34)
    ico = cache.ico
    assert ico.depth[ico.leaves].max() >= 1 and ico.face_count > 20, "the test needs split faces"
    n, m = len(mats), 240
    qmat = np.concatenate([np.full(160, GLOSSY), np.full(60, METAL), np.full(20, DIFFUSE)])
    s, omega = glossy_queries(rng, axis, m, qmat)
    look = cache.lookup(s)

    ws = brute_weights(cache, s)                                   # (m, n)
    omega = s.wo.astype(np.float64)  # the float32 directions the cache sees (weights at S_dir are sharp)
    wd = directional_weight(cache.settings.criteria, np.repeat(omega, n, axis=0),
                            np.tile(cache.records.sigma.astype(np.float64), (m, 1))).reshape(m, n)
    glossy_r = ctx.materials.spec_on[mats]
    same_mat = mats[None, :] == qmat[:, None]
    w = ws * wd
    valid = (w > 0) & same_mat & glossy_r[None, :]
    # the test discriminates: records of another material, and records with cos(omega, sigma) <= S_dir
    # although their sigma lies in omega's leaf face
    face_q, face_r = ico.leaf_of(omega), ico.leaf_of(sigma)
    assert ((w > 0) & ~same_mat & glossy_r[None, :]).sum() > 50
    assert ((ws > 0) & (wd == 0) & same_mat & (face_q[:, None] == face_r[None, :])).sum() > 50

    glossy_q = ctx.materials.spec_on[qmat]
    np.testing.assert_array_equal(look.glossy_count[glossy_q], valid.sum(axis=1)[glossy_q])
    np.testing.assert_array_equal(look.glossy_count[~glossy_q], 0)
    assert (look.glossy_count[glossy_q] > 0).mean() > 0.5
    wv = np.where(valid, w, 0.0)
    has = glossy_q & valid.any(axis=1)
    rec = cache.records
    lg = mg * bsdf.glossy_value(ctx.materials, rec.material, rec.normal, rec.sigma, rec.light_vector)
    expected = (wv @ lg) / wv.sum(axis=1, keepdims=True).clip(1e-300)
    # float32 cosines: w_sigma = (cos - S_dir) / (1 - S_dir) carries 1e-7 / (1 - S_dir) rounding
    np.testing.assert_allclose(look.glossy[has], expected[has], rtol=1e-3, atol=1e-7)
    # the diffuse part ignores direction and material: every record with a spatial weight, for the
    # queries whose material has a diffuse lobe (a pure metal skips the irradiance lookup)
    has_kd = ctx.materials.kd[qmat].max(axis=1) > 0
    np.testing.assert_array_equal(look.count[has_kd], (ws > 0).sum(axis=1)[has_kd])
    np.testing.assert_array_equal(look.count[~has_kd], 0)
    assert (~has_kd).any() and has_kd.any()
    # covered needs enough glossy records on glossy materials
    need = cache.settings.criteria.min_records
    np.testing.assert_array_equal(cache.covered(s, look),
                                  ((look.count >= need) | ~has_kd) & (~glossy_q | (look.glossy_count >= need)))


def test_glossy_lookup_face_records_and_cone(ctx):
    """Section 4.2.2's two halves on one record pair: omega's leaf face is searched, S_dir decides.

    * every valid record whose sigma lies in omega's own leaf face is used (the paper's minimum),
    * a record whose sigma lies in the neighbouring leaf, across the edge from omega but within
      S_dir of it, is used as well: the engine files glossy records under every leaf their S_dir cone
      overlaps (``Icosahedron.faces_near``), so lookups show no seams along face edges,
    * records beyond S_dir are not used, even in omega's own face.
    """
    cache = make_cache(ctx)
    ico = cache.ico
    # an edge of top face 0 and the face across it
    a, b, c = ico.verts[0]
    mid = (a + b) / np.linalg.norm(a + b)
    inward = c - np.dot(c, mid) * mid
    inward /= np.linalg.norm(inward)
    rot = lambda ang: np.cos(ang) * mid + np.sin(ang) * inward  # noqa: E731  (great circle through mid)
    omega = rot(np.radians(3.0))                     # in face 0, 3 degrees from the edge
    same_face = rot(np.radians(8.0))                 # 5 degrees from omega, same face
    across = rot(np.radians(-6.0))                   # 9 degrees from omega, the neighbouring face
    far = rot(np.radians(30.0))                      # 27 degrees: beyond S_dir = 0.95 (18.2 degrees)
    f0 = ico.leaf_of(omega[None])[0]
    assert ico.leaf_of(same_face[None])[0] == f0 and ico.leaf_of(far[None])[0] == f0
    assert ico.leaf_of(across[None])[0] != f0
    sig = np.array([same_face, across, far])
    f = fields(np.zeros((3, 3)), 0.3, material=GLOSSY, irradiance=(1.0, 1.0, 1.0),
               glossy_magnitude=[(1.0, 1.0, 1.0), (3.0, 3.0, 3.0), (100.0, 100.0, 100.0)])
    f["sigma"] = sig.astype(np.float32)
    f["normal"] = np.tile(np.float32(omega), (3, 1))  # tangent planes facing omega: A = B passes
    cache.insert(f)
    s = surface(np.zeros((1, 3)), mat=GLOSSY, normal=omega, wo=omega)
    look = cache.lookup(s)
    wd = directional_weight(cache.settings.criteria, np.tile(omega, (3, 1)), sig)
    assert wd[0] > 0 and wd[1] > 0 and wd[2] == 0
    assert look.glossy_count[0] == 2
    rec = cache.records
    f = bsdf.glossy_value(ctx.materials, rec.material, rec.normal, rec.sigma, rec.light_vector)[:, 0]
    expected = (wd[0] * 1.0 * f[0] + wd[1] * 3.0 * f[1]) / (wd[0] + wd[1])
    assert f[0] > 0 and f[1] > 0
    np.testing.assert_allclose(look.glossy[0, 0], expected, rtol=1e-5)


def test_the_change_rate_is_derived_at_insertion(ctx):
    """Lookups read |grad E| / E from the record; ``insert`` derives it from the gradient and E,
    and the weights lookups apply with it are section 4.2.1's from the gradient and E."""
    from ilv_engine.ilv.records import luminance_gradient
    from ilv_engine.sampling import luminance

    rng = np.random.default_rng(3)
    pos = np.c_[rng.uniform(-1, 1, (50, 2)), np.zeros(50)]
    f = fields(pos, 0.5, irradiance=(1.0, 0.8, 0.5))
    f["irradiance"] = f["irradiance"] * rng.uniform(0.2, 2.0, (50, 1)).astype(np.float32)
    f["gradient"] = rng.normal(size=(50, 3, 3)).astype(np.float32)
    cache = make_cache(ctx)
    cache.insert(f)
    grad = np.linalg.norm(luminance_gradient(f["gradient"]), axis=1)
    e = luminance(f["irradiance"])
    np.testing.assert_allclose(cache.records.change_rate, grad / e, rtol=1e-5)
    # the weights lookups apply, against section 4.2.1's formula written out here from the gradient
    # and E (coplanar records and points, equal normals: the curvature factor is 1, none is behind)
    a = (pos + rng.normal(size=(50, 3)) * [0.1, 0.1, 0.0]).astype(np.float32)
    look = cache.lookup(surface(a))
    radius = cache.records.radius.astype(np.float64)
    dist = np.linalg.norm(a[:, None, :].astype(np.float64) - pos[None], axis=2)  # (points, records)
    change = dist * (grad / e)[None]
    valid = (dist < radius[None]) & (change < Criteria().irradiance_change)
    w = np.where(valid, (1.0 - dist / radius[None]) / (1.0 + change), 0.0)
    assert ((dist < radius[None]) & ~valid).sum() > 20, "the change criterion must reject some records"
    np.testing.assert_array_equal(look.count, valid.sum(axis=1))
    np.testing.assert_allclose(look.weight, w.sum(axis=1) / np.maximum(valid.sum(axis=1), 1), rtol=1e-4, atol=1e-6)
    assert (look.weight > 0).sum() > 40


def test_irradiance_lookup_matches_the_oracle(rng):
    """The diffuse lookup's compiled pass (containment, weights w_B and the weighted sums) against
    the numpy oracle: the same valid records and uses, the same sums to float rounding."""
    from oracles import ilv as oracle
    from test_ilv_render import rendered_cache

    cache = rendered_cache()
    rec = cache.records
    pick = rng.integers(0, len(rec), 4000)
    p = (rec.position[pick] + rng.normal(0, 0.03, (4000, 3))).astype(np.float32)
    n = rec.normal[pick] + rng.normal(0, 0.2, (4000, 3)).astype(np.float32)
    n = (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(np.float32)
    s = Surface(p, n, n, n, n, rec.material[pick], n, None)
    # the oracle is the interpolation without the leak guard's occlusion rays (the guard's own
    # tests, and its sums against these, are in test_ilv_mitigations)
    cache.settings = dataclasses.replace(cache.settings, leak_guard=False)
    count, weight, irradiance, caustic, uses = oracle.lookup_irradiance(cache, s)
    before = rec.uses.copy()
    look = cache.lookup(s)
    assert (count > 0).mean() > 0.5 and (count == 0).any()  # most points find records, some none
    np.testing.assert_array_equal(look.count, count)
    np.testing.assert_array_equal(rec.uses - before, uses)
    for name, want in (("irradiance", irradiance), ("caustic", caustic), ("weight", weight)):
        np.testing.assert_allclose(getattr(look, name), want, rtol=1e-5, atol=1e-9, err_msg=name)
