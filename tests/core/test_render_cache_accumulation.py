"""Accumulation in the render cache's points (issue 14, part C): ``PointCache.accumulate`` and the
sample facts it reads (``render_cache.samples``: footprints, view dependence, subpixel offsets)."""
import numpy as np
import pytest

from ilv_engine.camera import generate_rays
from ilv_engine.materials import MaterialTable
from ilv_engine.render_cache import points as points_module
from ilv_engine.render_cache.points import K_SIGMA, N_MAX, REJECT_MIN, PointCache
from ilv_engine.render_cache.samples import pixel_footprint, subpixel, unfilled_first, view_dependence
from ilv_engine.sampling import luminance
from ilv_engine.scene import Camera, Materials

EYE = np.float32([0.0, 0.0, 5.0])
UP = np.float32([[0.0, 0.0, 1.0]])   # a floor's normal, facing the eye above it
DOWN = np.float32([[0.0, 0.0, -1.0]])  # the eye looks straight down at it


def one_point(radiance=(1.0, 1.0, 1.0), obj=3, glossy=False, delta=False, view=1, normal=UP):
    """A cache with one floor point at the origin seen by view ``view`` from EYE; (cache, slot)."""
    pc = PointCache(16)
    slot = pc.add(np.zeros((1, 3), np.float32), np.float32([radiance]), obj=np.int32([obj]), view=view,
                  normal=normal, glossy=np.bool_([glossy]), delta=np.bool_([delta]), view_dir=DOWN)
    return pc, slot


def moving(pc, slot, radiance, position=(0.0, 0.0, 0.0), obj=3, normal=UP, direction=DOWN, footprint=0.01,
           view=2, s_dir=0.95):
    """One sample of a moving camera's view ``view`` landing on ``slot``: (taken, shown)."""
    taken, shown = pc.accumulate(slot, view, False, EYE, np.float32([position]), np.float32([radiance]),
                                 np.float32([0.5]), np.int32([obj]), np.float32(normal), np.float32(direction),
                                 np.float32([footprint]), s_dir)
    return bool(taken[0]), shown[0]


def test_a_moving_camera_keeps_the_running_mean_and_welfords_m2():
    rng = np.random.default_rng(1)
    values = rng.uniform(0.5, 1.5, (20, 3)).astype(np.float32)
    pc, slot = one_point(values[0])
    for k, v in enumerate(values[1:], start=2):
        taken, shown = moving(pc, slot, v, position=(0.001 * k, 0.0, 0.0), view=k)
        assert taken
        np.testing.assert_allclose(shown, values[:k].mean(axis=0), rtol=1e-5)
    s = slot[0]
    assert pc.samples[s] == 20
    np.testing.assert_allclose(pc.radiance[s], values.mean(axis=0), rtol=1e-5)
    lum = luminance(values.astype(np.float64))
    np.testing.assert_allclose(pc.m2[s], ((lum - lum.mean()) ** 2).sum(), rtol=1e-4)
    # the position is the mean of the samples' hits; the sample's W, view and age 0 are kept
    assert pc.position[s, 0] == pytest.approx(0.001 * np.arange(2, 21).sum() / 20, rel=1e-4)
    assert (pc.weight[s], pc.view[s], pc.age[s]) == (0.5, 20, 0)
    assert pc.change[s] > 0


def test_the_count_is_capped_and_the_newest_sample_keeps_weighing_one_over_n_max():
    pc, slot = one_point((1.0, 1.0, 1.0))
    for k in range(N_MAX - 1):  # N_MAX samples of 1 or 3 (alternating): mean 2 - 1 / N_MAX ... and a variance
        moving(pc, slot, (3.0,) * 3 if k % 2 == 0 else (1.0,) * 3, view=k + 2)
    assert pc.samples[slot[0]] == N_MAX
    variance = pc.m2[slot[0]] / (N_MAX - 1)
    mean = pc.radiance[slot[0], 0]
    taken, shown = moving(pc, slot, (2.5,) * 3, view=100)
    assert taken and pc.samples[slot[0]] == N_MAX  # capped
    assert shown[0] == pytest.approx(mean + (2.5 - mean) / N_MAX, rel=1e-6)
    lum = (2.5 - mean) * (2.5 - shown[0])
    assert pc.m2[slot[0]] == pytest.approx(variance * (N_MAX - 2) + lum, rel=1e-5)  # m2 / (n - 1) kept, then added


@pytest.mark.parametrize("change, why", [
    (dict(obj=4), "another object"),
    (dict(normal=np.float32([[0.0, 0.4, 0.9165]])), "a normal 24 degrees off"),
    (dict(position=(0.02, 0.0, 0.0)), "two footprints away"),
    (dict(normal=np.zeros((1, 3), np.float32), obj=-1), "the background"),
])
def test_a_sample_of_another_surface_becomes_a_new_point(change, why):
    pc, slot = one_point()
    taken, shown = moving(pc, slot, (5.0,) * 3, **change)
    assert not taken, why
    assert shown[0] == 5.0 and pc.samples[slot[0]] == 1 and pc.radiance[slot[0], 0] == 1.0
    taken, _ = moving(pc, slot, (5.0,) * 3, position=(0.014, 0.0, 0.0))  # 1.4 footprints: the same surface
    assert taken


def test_a_footprint_stretches_on_a_surface_seen_at_a_grazing_angle():
    # a ray at 60 degrees to the normal: a pixel covers twice as much of the floor
    slant = np.float32([[np.sin(np.pi / 3), 0.0, -np.cos(np.pi / 3)]])
    for dx, taken in ((0.028, True), (0.032, False)):
        pc, slot = one_point()
        assert moving(pc, slot, (1.0,) * 3, position=(dx, 0.0, 0.0), direction=slant)[0] == taken


def test_background_points_take_background_samples():
    pc, slot = one_point(obj=-1, normal=np.zeros((1, 3), np.float32))
    assert moving(pc, slot, (0.2,) * 3, obj=-1, normal=np.zeros((1, 3), np.float32))[0]
    assert not moving(pc, slot, (0.2,) * 3)[0]  # a floor sample on a background point


def test_glossy_points_take_samples_within_s_dir_and_delta_points_only_their_own_views():
    pc, slot = one_point(glossy=True)
    within = np.float32([[np.sin(0.25), 0.0, -np.cos(0.25)]])  # cos 0.969 > 0.95
    beyond = np.float32([[np.sin(0.4), 0.0, -np.cos(0.4)]])    # cos 0.921
    assert not moving(pc, slot, (1.0,) * 3, direction=beyond)[0]
    assert moving(pc, slot, (1.0,) * 3, direction=beyond, s_dir=0.9)[0]  # the criterion's own S_dir
    assert moving(pc, slot, (1.0,) * 3, direction=within, view=3)[0]
    np.testing.assert_allclose(pc.view_dir[slot[0]], DOWN[0])  # the first view's direction stays
    pc, slot = one_point(glossy=True, delta=True, view=7)
    assert not moving(pc, slot, (1.0,) * 3, view=8)[0]  # a mirror: another view never
    taken, _ = pc.accumulate(slot, 7, True, EYE, np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32),
                             np.ones(1, np.float32), np.int32([3]), UP, DOWN, np.float32([0.01]))
    assert taken[0]  # ... its own still view: progressive refinement


def test_history_rejection_restarts_a_point_whose_signal_changed():
    rng = np.random.default_rng(2)
    pc, slot = one_point((1.0,) * 3)
    for k in range(REJECT_MIN + 4):
        assert moving(pc, slot, (1.0 + 0.05 * rng.standard_normal(),) * 3, view=k + 2)[0]
    n = pc.samples[slot[0]]
    sigma = np.sqrt(pc.m2[slot[0]] / (n - 1))
    floor = points_module.SIGMA_FLOOR * pc.radiance[slot[0], 0] + points_module.CHANGE_FLOOR
    near = 1.0 + 0.9 * K_SIGMA * max(sigma, floor)
    assert moving(pc, slot, (near,) * 3, view=50)[0]  # noise: within K_SIGMA
    taken, shown = moving(pc, slot, (3.0,) * 3, view=51)  # the signal changed
    assert not taken and not pc.alive[slot[0]] and shown[0] == 3.0
    # too few samples to know their spread: no rejection
    pc, slot = one_point((1.0,) * 3)
    assert moving(pc, slot, (3.0,) * 3)[0]


def test_a_still_views_own_point_takes_a_silhouette_sample_and_becomes_mixed():
    pc, slot = one_point((1.0,) * 3, view=5)
    far = np.float32([[0.0, 0.0, -100.0]])  # the sample missed the floor: the background behind
    taken, shown = pc.accumulate(slot, 5, True, EYE, far, np.zeros((1, 3), np.float32), np.ones(1, np.float32),
                                 np.int32([-1]), np.zeros((1, 3), np.float32), DOWN, np.float32([0.2]))
    assert taken[0] and pc.mixed[slot[0]] and shown[0, 0] == pytest.approx(0.5)
    np.testing.assert_array_equal(pc.position[slot[0]], 0.0)  # a mixed point stays where it was
    assert not moving(pc, slot, (1.0,) * 3, view=6)[0]  # other views take no mixed point


def test_samples_without_a_point_and_dead_points_are_new_points():
    pc, slot = one_point()
    pc.alive[slot] = False
    assert not moving(pc, slot, (1.0,) * 3)[0]
    assert not moving(pc, np.int64([-1]), (1.0,) * 3)[0]


def test_view_dependence_of_the_materials():
    m = Materials()
    m.add("wall", base_color=(0.7, 0.7, 0.7))                      # Principled's default specular: 5 % of it
    m.add("dark", base_color=(0.05, 0.05, 0.05))                   # the same layer on a dark base: glossy
    m.add("matte", base_color=(0.05, 0.05, 0.05), specular=0.0)
    m.add("metal", base_color=(0.9, 0.6, 0.3), metallic=1.0, roughness=0.4)
    m.add("mirror", metallic=1.0, roughness=0.0)
    m.add("glass", transmission=1.0, roughness=0.0)
    glossy, delta = view_dependence(MaterialTable.build(m), np.int32([0, 1, 2, 3, 4, 5, -1]))
    np.testing.assert_array_equal(glossy, [False, True, False, True, True, True, False])
    np.testing.assert_array_equal(delta, [False, False, False, False, True, True, False])


@pytest.mark.parametrize("ortho", [False, True])
def test_a_pixels_footprint_and_where_a_point_lies_in_its_pixel(ortho):
    cam = Camera.look_at((0, -4, 1), (0, 0, 1), fov_deg=50, width=40, height=40, ortho_scale=3.0 if ortho else None)
    assert cam.is_ortho == ortho
    c2w = np.linalg.inv(cam.view_matrix)
    eye, fwd = c2w[:3, 3], -c2w[:3, 2]
    o, d = generate_rays(cam, np.array([19.5, 20.5]), np.array([20.0, 20.0]))  # two neighbours at the centre
    for depth in (2.0, 6.0):
        at = [o[k] + d[k] * (depth - (o[k] - eye) @ fwd) / (d[k] @ fwd) for k in range(2)]
        width = np.linalg.norm(at[1] - at[0])
        np.testing.assert_allclose(pixel_footprint(cam, np.float32([at[0]])), width, rtol=2e-3)
        if ortho:
            assert width == pytest.approx(3.0 / 40, rel=1e-3)
    px, py = np.array([10.25, 30.5]), np.array([7.75, 20.1])
    o, d = generate_rays(cam, px, py)
    p = o + d * np.float32([[3.0], [6.0]])
    idx = np.floor(py).astype(np.int64) * 40 + np.floor(px).astype(np.int64)
    np.testing.assert_allclose(subpixel(cam, p, idx), np.stack([px % 1, py % 1], axis=1), atol=2e-3)


def test_unfilled_holes_get_the_samples_first():
    rng = np.random.default_rng(0)
    unfilled = np.zeros(100, bool)
    unfilled[[3, 50, 97]] = True
    chosen = np.arange(0, 100, 5)  # 20 pixels, 50 among them
    idx = unfilled_first(chosen, unfilled, 20, rng)
    assert len(idx) == 20 and len(np.unique(idx)) == 20 and np.all(np.diff(idx) > 0)
    assert {3, 50, 97} <= set(idx.tolist()) and set(idx.tolist()) - {3, 97} <= set(chosen.tolist())
    few = unfilled_first(chosen, np.arange(100) < 40, 10, rng)
    assert len(few) == 10 and (few < 40).all()
    np.testing.assert_array_equal(unfilled_first(chosen, np.zeros(100, bool), 20, rng), chosen)


def still(pc, slot, radiance, view=1):
    """One sample of the still view ``view`` (the point's own) landing on ``slot``: (taken, shown)."""
    taken, shown = pc.accumulate(slot, view, True, EYE, np.zeros((1, 3), np.float32), np.float32([radiance]),
                                 np.float32([0.5]), np.int32([3]), UP, DOWN, np.float32([0.01]))
    return bool(taken[0]), shown[0]


def test_a_still_views_own_point_averages_every_sample_past_n_max():
    """Progressive refinement converges: no cap on a still view's own samples (with the cap the mean of
    alternating 1 / 3 samples would keep moving by 1 / N_MAX of each)."""
    pc, slot = one_point((1.0,) * 3, view=1)
    for k in range(1, 3 * N_MAX):
        assert still(pc, slot, (3.0,) * 3 if k % 2 else (1.0,) * 3)[0]
    assert pc.samples[slot[0]] == 3 * N_MAX
    assert pc.radiance[slot[0], 0] == pytest.approx(2.0, abs=1e-5)
    taken, shown = still(pc, slot, (3.0,) * 3)
    assert shown[0] == pytest.approx(2.0 + 1.0 / (3 * N_MAX + 1), rel=1e-5)


def test_a_sample_that_is_not_finite_goes_into_no_point():
    pc, slot = one_point((1.0,) * 3, view=1)
    for value in (np.nan, np.inf):
        assert not moving(pc, slot, (value,) * 3)[0]
        assert not still(pc, slot, (value,) * 3)[0]
    assert pc.samples[slot[0]] == 1 and np.isfinite(pc.radiance[slot[0]]).all() and pc.m2[slot[0]] == 0


def test_a_resized_cache_keeps_the_view_that_last_sampled_each_point():
    pc = PointCache(8)
    pc.add(np.zeros((3, 3), np.float32), np.ones((3, 3), np.float32), view=7)
    pc.add(np.ones((2, 3), np.float32), np.ones((2, 3), np.float32), view=9)
    big = pc.resized(32)
    assert sorted(big.view[big.alive].tolist()) == [7, 7, 7, 9, 9]
    small = pc.resized(2)  # (more points than slots: the last ones stay, with their views)
    assert sorted(small.view[small.alive].tolist()) == [9, 9]
