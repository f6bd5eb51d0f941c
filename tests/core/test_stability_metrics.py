"""Issue 16's stability metrics: the worst pixels' error, the blotch share of the error's energy
(``metrics``) and the temporal flicker of an orbit (``flicker``), on constructed images and a
static core scene whose "images" are functions of the world position seen."""
import numpy as np
import pytest

from core_util import box
from ilv_engine import flicker, metrics
from ilv_engine.camera import orbit_cameras
from ilv_engine.scene import Camera, SceneModel
from ilv_engine.tracer import Tracer

# -- worst_error and blotch_share ------------------------------------------------------------


def test_worst_error_is_the_mean_of_the_worst_pixels():
    ref = np.ones((50, 40, 3))
    img = ref.copy()
    flat = img.reshape(-1, 3)
    flat[:10] = 2.0          # 10 of 2000 pixels (0.5 %): relMSE 1 / 1.01 each
    flat[10:20, 0] = 1.5     # 10 more: one channel off by 0.5 -> 0.25 / 1.01 / 3
    worst = 1.0 / 1.01
    second = 0.25 / 1.01 / 3.0
    assert metrics.worst_error(img, ref, share=0.005) == pytest.approx(worst, rel=1e-12)
    assert metrics.worst_error(img, ref, share=0.01) == pytest.approx((worst + second) / 2, rel=1e-12)
    assert metrics.worst_error(img, ref, share=0.02) == pytest.approx((worst + second) / 4, rel=1e-12)
    # all pixels: the ordinary relMSE; far above it for a few bad pixels
    assert metrics.worst_error(img, ref, share=1.0) == pytest.approx(metrics.relmse(img, ref), rel=1e-12)
    assert metrics.worst_error(img, ref) > 50 * metrics.relmse(img, ref)
    assert metrics.worst_error(ref, ref) == 0.0
    with pytest.raises(ValueError):
        metrics.worst_error(img, ref, share=0.0)
    with pytest.raises(ValueError):
        metrics.worst_error(img[:10], ref)


def _blob(shape, centre, sigma):
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    return np.exp(-((xx - centre[0]) ** 2 + (yy - centre[1]) ** 2) / (2.0 * sigma ** 2))


@pytest.mark.parametrize("radius", [2.0, 3.0])
def test_blotch_share_tells_noise_from_blotches(radius):
    rng = np.random.default_rng(1)
    ref = np.full((160, 160, 3), 0.4)
    noise = ref * (1.0 + 0.2 * rng.standard_normal((160, 160, 1)))
    white = 1.0 / (4.0 * np.pi * radius ** 2)  # the Gaussian's sum of squares
    assert metrics.blotch_share(noise, ref, radius=radius) == pytest.approx(white, rel=0.15)
    # irradiance-cache blotches: smooth patches of wrong brightness, a few records wide
    patches = 0.3 * _blob((160, 160), (50, 60), 14) - 0.25 * _blob((160, 160), (110, 100), 10)
    blotchy = ref * (1.0 + patches[..., None])
    assert metrics.blotch_share(blotchy, ref, radius=radius) > 0.85
    # the blotches under the noise: between the two
    both = metrics.blotch_share(blotchy + (noise - ref), ref, radius=radius)
    assert white * 3 < both < 0.85
    assert metrics.blotch_share(ref, ref, radius=radius) == 0.0
    assert np.isnan(metrics.blotch_share(np.full_like(ref, np.nan), ref))


def test_blotch_share_is_relative_to_the_reference():
    # the same relative error pattern on a dark and a bright image: the same share
    rng = np.random.default_rng(2)
    pattern = 0.3 * _blob((64, 64), (20, 30), 6)[..., None] + 0.1 * rng.standard_normal((64, 64, 1))
    dark, bright = np.full((64, 64, 3), 2.0), np.full((64, 64, 3), 20.0)
    a = metrics.blotch_share(dark * (1 + pattern), dark)
    b = metrics.blotch_share(bright * (1 + pattern), bright)
    assert a == pytest.approx(b, rel=1e-3)


def test_gaussian_blur_keeps_a_constant_and_mirrors_the_edges():
    img = np.full((12, 9), 3.0)
    np.testing.assert_allclose(metrics.gaussian_blur(img, 2.0), 3.0, rtol=1e-12)
    ramp = np.tile(np.arange(9.0), (12, 1))
    out = metrics.gaussian_blur(ramp, 1.5)
    np.testing.assert_allclose(out[:, 4], 4.0, atol=1e-9)  # symmetric about the centre column
    assert out[0, 0] > 0.0 and out[0, -1] < 8.0             # mirrored (not zero-padded) edges
    impulse = np.zeros((41, 41))
    impulse[20, 20] = 1.0
    k = metrics.gaussian_blur(impulse, 3.0)
    assert k.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.sum(k ** 2) == pytest.approx(1.0 / (4.0 * np.pi * 9.0), rel=0.01)


# -- flicker on a static core scene ----------------------------------------------------------


def scene():
    """A 4 x 4 x 2.5 m room with a block near the camera (the orbit reveals what it hid) and a
    second one on the floor."""
    sc = SceneModel()
    m = sc.materials.add("grey")
    sc.add_mesh(box((-2, -2, 0), (2, 2, 2.5)), m, name="Room")
    sc.add_mesh(box((-0.5, -0.9, 0), (-0.1, -0.5, 1.4)), m, name="Column")
    sc.add_mesh(box((0.4, 0.6, 0), (1.2, 1.4, 0.6)), m, name="Block")
    return sc


def orbit(frames=4, degrees=6.0, w=48, h=40):
    sc = scene()
    cam = Camera.look_at((0.3, -1.8, 1.3), (-0.2, 1.5, 0.8), fov_deg=75, width=w, height=h)
    return sc, Tracer(sc.triangles, threads=1), orbit_cameras(cam, sc, frames, degrees)


def face_shading(hits):
    """A radiance constant on each plane of the scene (a function of the normal and the plane's
    offset): static, and exactly reproduced by a warp away from edges."""
    n = hits.normal.astype(np.float64)
    offset = np.einsum("ijc,ijc->ij", n, hits.position.astype(np.float64))
    base = 0.3 + 0.2 * n + 0.05 * np.round(offset, 3)[..., None]
    return np.where(hits.hit[..., None], base, 0.0)


def smooth_shading(hits):
    """A radiance varying smoothly over the surfaces (static)."""
    p = hits.position.astype(np.float64)
    v = 0.5 + 0.2 * np.sin(1.3 * p[..., 0]) * np.cos(0.9 * p[..., 1]) + 0.1 * p[..., 2]
    return np.where(hits.hit[..., None], v[..., None] * np.array([1.0, 0.8, 0.6]), 0.0)


def test_first_hits_of_a_floor():
    sc = SceneModel()
    sc.add_mesh(box((-1, -1, -0.1), (1, 1, 0.0)), sc.materials.add("floor"))
    cam = Camera.look_at((0, 0, 2.0), (0, 0, 0), up=(0, 1, 0), fov_deg=90, width=16, height=16, near=0.1)
    hits = flicker.first_hits(Tracer(sc.triangles, threads=1), cam)
    assert hits.position.shape == (16, 16, 3) and hits.prim.dtype == np.int32
    assert hits.hit[4:12, 4:12].all() and not hits.hit[0, 0]  # the floor spans +-1 m: the corners see nothing
    h = hits.hit
    np.testing.assert_allclose(hits.position[h][:, 2], 0.0, atol=1e-5)
    np.testing.assert_allclose(hits.normal[h], np.tile([0.0, 0.0, 1.0], (h.sum(), 1)), atol=1e-6)  # facing the eye
    # depth: the distance from the ray's origin on the near plane (0.1 m below the eye along the axis)
    eye = np.array([0.0, 0.0, 2.0])
    dist_eye = np.linalg.norm(hits.position[h] - eye, axis=1)
    cos = 2.0 / dist_eye
    np.testing.assert_allclose(hits.depth[h], dist_eye - 0.1 / cos, rtol=1e-5)
    assert np.isinf(hits.depth[~h]).all() and (hits.prim[~h] == -1).all()


def test_warp_reproduces_a_static_shading_and_drops_the_disoccluded():
    sc, tr, cams = orbit(frames=2, degrees=8.0)
    h0, h1 = (flicker.first_hits(tr, c) for c in cams)
    warped, valid = flicker.warp_previous(smooth_shading(h0), h0, cams[0], h1, cams[1])
    assert 0.5 < valid.mean() < 0.95
    # bilinear interpolation's error only: largest on the ceiling seen at a grazing angle
    rel = np.abs(warped[valid] - smooth_shading(h1)[valid]).max(axis=1) / smooth_shading(h1)[valid].max(axis=1)
    assert np.median(rel) < 5e-4 and rel.max() < 1e-2
    assert not warped[~valid].any()
    # every valid pixel's point was visible from the previous camera ...
    eye0 = cams[0].position
    x = h1.position[valid].astype(np.float64)
    to = x - eye0
    dist = np.linalg.norm(to, axis=1)
    blocked = tr.occluded(np.tile(eye0, (len(x), 1)).astype(np.float32), (to / dist[:, None]).astype(np.float32),
                          (dist * 0.995).astype(np.float32))
    assert not blocked.any()
    # ... and the pixels the column hid in frame 0 (surfaces seen now, away from edges) are not valid
    candidates = h1.hit & ~flicker.edge_pixels(h1)
    y = h1.position[candidates].astype(np.float64)
    to = y - eye0
    dist = np.linalg.norm(to, axis=1)
    hidden = tr.occluded(np.tile(eye0, (len(y), 1)).astype(np.float32), (to / dist[:, None]).astype(np.float32),
                         (dist * 0.99).astype(np.float32))
    assert hidden.sum() >= 10
    assert not valid[candidates][hidden].any()


def test_static_shading_has_no_flicker():
    sc, tr, cams = orbit()
    hits = [flicker.first_hits(tr, c) for c in cams]
    faces = [face_shading(h) for h in hits]
    out = flicker.temporal_flicker(faces, cams, tr)
    assert len(out["per_pair"]) == len(cams) - 1
    assert out["flicker"] < 1e-6
    assert 0.5 < out["mask_share"] < 0.95
    assert out["reference_flicker"] is None and out["ratio"] is None
    smooth = flicker.temporal_flicker([smooth_shading(h) for h in hits], cams, tr)
    assert smooth["flicker"] < 2e-3  # bilinear interpolation of a smooth function only


def test_per_frame_noise_flickers_at_its_level():
    sc, tr, cams = orbit(frames=5)
    rng = np.random.default_rng(3)
    sigma = 0.05
    hits = [flicker.first_hits(tr, c) for c in cams]
    clean = [face_shading(h) for h in hits]
    noisy = [c * (1.0 + sigma * rng.standard_normal(c.shape[:2] + (1,))) for c in clean]
    out = flicker.temporal_flicker(noisy, cams, tr)
    # |n_k - W(n_{k-1})|: the warp's bilinear weights w keep sum w^2 in [1/4, 1] of the noise's
    # variance, so the mean absolute change is sqrt(2 / pi) sigma sqrt(1 + sum w^2)
    low, high = np.sqrt(2 / np.pi) * sigma * np.sqrt(1.25), np.sqrt(2 / np.pi) * sigma * np.sqrt(2.0)
    assert 0.95 * low < out["flicker"] < 1.05 * high
    assert all(0.9 * low < f < 1.1 * high for f in out["per_pair"])
    # twice the noise, twice the flicker
    louder = [c * (1.0 + 2 * sigma * rng.standard_normal(c.shape[:2] + (1,))) for c in clean]
    assert flicker.temporal_flicker(louder, cams, tr)["flicker"] == pytest.approx(2 * out["flicker"], rel=0.1)
    # the images as their own references: ratio 1, the same figure
    same = flicker.temporal_flicker(noisy, cams, tr, references=noisy)
    assert same["ratio"] == pytest.approx(1.0, rel=1e-12)
    assert same["reference_flicker"] == pytest.approx(same["flicker"], rel=1e-12)
    # a converged reference: the noisy orbit flickers far more than it
    vs_clean = flicker.temporal_flicker(noisy, cams, tr, references=clean)
    assert vs_clean["reference_flicker"] < 1e-6 and vs_clean["ratio"] > 1e3
    assert vs_clean["flicker"] == pytest.approx(out["flicker"], rel=0.1)


def test_mask_leaves_out_where_the_reference_changes():
    sc, tr, cams = orbit(frames=4)
    hits = [flicker.first_hits(tr, c) for c in cams]
    # a highlight that moves across the picture (as a glossy lobe moves with the eye): in the
    # images and the references alike
    frames = []
    for k, h in enumerate(hits):
        spot = 2.0 * _blob(h.prim.shape, (10 + 8 * k, 20), 3.0)[..., None]
        frames.append(face_shading(h) * (1.0 + spot))
    without = flicker.temporal_flicker(frames, cams, tr)
    assert without["flicker"] > 0.02  # the moving highlight counts without references
    both = flicker.temporal_flicker(frames, cams, tr, references=frames)
    # where the reference changes is not the method's flicker (the highlight's faint tails, changes
    # under static_tolerance, stay in the mask)
    assert both["flicker"] < 0.1 * without["flicker"]
    assert both["mask_share"] < without["mask_share"] - 0.05
    # a tolerance that accepts any change keeps the highlight in the mask
    loose = flicker.temporal_flicker(frames, cams, tr, references=frames, static_tolerance=1e9)
    assert loose["mask_share"] == pytest.approx(without["mask_share"])
    assert loose["ratio"] == pytest.approx(1.0)


def test_bad_input_is_named():
    sc, tr, cams = orbit(frames=2)
    img = np.zeros((40, 48, 3))
    with pytest.raises(ValueError, match="two or more frames"):
        flicker.temporal_flicker([img], cams[:1], tr)
    with pytest.raises(ValueError, match="camera"):
        flicker.temporal_flicker([img, np.zeros((10, 10, 3))], cams, tr)
    with pytest.raises(ValueError, match="references"):
        flicker.temporal_flicker([img, img], cams, tr, references=[img])


def test_a_view_of_nothing_has_no_flicker_figures():
    # cameras far outside the room looking away from it see no surface: no pair has a mask, so
    # every figure is NaN (was: a ratio of inf)
    sc = scene()
    cam = Camera.look_at((0.0, -30.0, 1.0), (0.0, -60.0, 1.0), fov_deg=40, width=16, height=12)
    tracer = Tracer(sc.triangles, threads=1)
    cams = orbit_cameras(cam, sc, 3, 2.0)
    frames = [np.zeros((12, 16, 3)) for _ in cams]
    out = flicker.temporal_flicker(frames, cams, tracer, references=frames)
    assert out["mask_share"] == 0.0
    assert np.isnan(out["flicker"]) and np.isnan(out["reference_flicker"]) and np.isnan(out["ratio"])
