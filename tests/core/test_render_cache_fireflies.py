"""``render_cache.fireflies``: a pixel of few samples far above every sampled pixel near it is shown clamped."""
import numpy as np
import pytest
from oracles import render_cache as oracle

from ilv_engine.render_cache.fireflies import FLOOR, RATIO, TARGET, clamp_fireflies
from ilv_engine.sampling import luminance


def _grey(h, w, value=0.5):
    return np.full((h, w, 3), value, np.float32)


@pytest.mark.parametrize("radius", [1, 3, 7])
def test_the_clamp_matches_its_oracle(radius):
    rng = np.random.default_rng(radius)
    H, W = 64, 80
    img = (rng.random((H, W, 3)) * rng.choice([0.1, 1.0, 1000.0], (H, W), p=[0.3, 0.69, 0.01])[..., None]).astype(
        np.float32)
    count = rng.choice([0, 1, 3, TARGET - 1, TARGET, 40], (H, W), p=[0.5, 0.2, 0.1, 0.05, 0.05, 0.1]).astype(np.int32)
    for vouch in (None, rng.random((H, W)) < 0.7):
        got, k = clamp_fireflies(img, count, radius, vouch=vouch)
        want, kw = oracle.clamp_fireflies(img, count, radius, vouch=vouch)
        assert k == kw and k >= 5
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=0)


def test_a_lone_bright_sample_is_clamped_and_a_bright_patch_is_kept():
    img, count = _grey(20, 20), np.ones((20, 20), np.int32)
    img[5, 5] = 100.0                 # a firefly: one sample among grey ones
    img[12:15, 12:15] = 100.0         # a highlight: nine pixels that vouch for each other
    out, k = clamp_fireflies(img, count, 2)
    assert k == 1
    assert luminance(out[5, 5]) == pytest.approx(RATIO * (0.5 + FLOOR), rel=1e-5)
    np.testing.assert_array_equal(out[12:15, 12:15], img[12:15, 12:15])
    out[5, 5] = img[5, 5]
    np.testing.assert_array_equal(out, img)  # nothing else changed


def test_its_colour_is_scaled_not_replaced():
    img, count = _grey(9, 9), np.ones((9, 9), np.int32)
    img[4, 4] = (90.0, 30.0, 3.0)
    out, _ = clamp_fireflies(img, count, 2)
    np.testing.assert_allclose(out[4, 4] / out[4, 4, 0], img[4, 4] / img[4, 4, 0], rtol=1e-5)
    assert out[4, 4, 0] < img[4, 4, 0]


def test_what_is_well_sampled_alone_or_a_hole_is_kept():
    img, count = _grey(15, 15), np.ones((15, 15), np.int32)
    img[3, 3] = 100.0
    count[3, 3] = TARGET          # its own samples tell: a converging pixel is never clamped
    img[10, 10] = 100.0
    count[8:13, 8:13] = 0
    count[10, 10] = 1             # no sampled pixel within the radius: nothing to compare it with
    img[0, 14] = 100.0
    count[0, 14] = 0              # a hole holds no sample of its own
    out, k = clamp_fireflies(img, count, 2)
    assert k == 0
    np.testing.assert_array_equal(out, img)


def test_holes_do_not_vouch_for_a_firefly():
    img, count = _grey(11, 11), np.ones((11, 11), np.int32)
    img[5, 5] = 100.0
    img[5, 6] = 100.0
    count[5, 6] = 0               # a hole the fill copied the firefly into
    out, k = clamp_fireflies(img, count, 2)
    assert k == 1 and luminance(out[5, 5]) < 3.0


def test_a_dark_neighbourhood_still_lets_dim_light_through():
    img, count = np.zeros((9, 9, 3), np.float32), np.ones((9, 9), np.int32)
    img[4, 4] = 0.03              # within RATIO x FLOOR of black neighbours
    out, k = clamp_fireflies(img, count, 2)
    assert k == 0 and out[4, 4, 0] == pytest.approx(0.03)


def test_pixels_that_may_not_vouch_leave_a_bright_patch_clamped():
    """A patch of bright pixels each of which may not vouch (the viewport's glass points of older
    views) is clamped against the others; where they may, the patch stands."""
    img, count = _grey(16, 16), np.ones((16, 16), np.int32)
    img[6:9, 6:9] = 60.0
    vouch = np.ones((16, 16), bool)
    vouch[6:9, 6:9] = False
    out, k = clamp_fireflies(img, count, 2, vouch=vouch)
    assert k == 9
    np.testing.assert_allclose(luminance(out[6:9, 6:9]), RATIO * (0.5 + FLOOR), rtol=1e-5)
    out, k = clamp_fireflies(img, count, 2)
    assert k == 0
