"""The viewport's float texture drawn into an offscreen buffer (headless GPU through EGL)."""
import numpy as np
import pytest

from ilv_engine.blender.draw import ImageTexture


@pytest.fixture(scope="module")
def gpu_ready():
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x = scene.render.resolution_y = 8
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    bpy.ops.render.render()  # creates the GPU context headless
    import gpu

    return gpu


def draw_and_read(gpu, image):
    from mathutils import Matrix

    h, w = image.shape[:2]
    off = gpu.types.GPUOffScreen(w, h, format="RGBA32F")
    tex = ImageTexture()
    with off.bind():
        fb = gpu.state.active_framebuffer_get()
        fb.clear(color=(0.0, 0.0, 0.0, 0.0))
        with gpu.matrix.push_pop(), gpu.matrix.push_pop_projection():
            gpu.matrix.load_identity()
            proj = Matrix.Identity(4)
            proj[0][0], proj[1][1] = 2.0 / w, 2.0 / h
            proj[0][3], proj[1][3] = -1.0, -1.0
            gpu.matrix.load_projection_matrix(proj)
            tex.update(image, 1)
            tex.draw(0, 0, w, h)
        buf = fb.read_color(0, 0, w, h, 4, 0, "FLOAT")
    buf.dimensions = w * h * 4
    out = np.array(buf[:], np.float32).reshape(h, w, 4)[::-1]
    off.free()
    return out, tex


def test_float_image_survives_the_texture_round_trip(gpu_ready):
    rng = np.random.default_rng(0)
    image = (rng.random((12, 20, 3)) * 4).astype(np.float32)
    image[0, 0] = 70000.0  # beyond half-float range: a 32-bit texture keeps it
    out, tex = draw_and_read(gpu_ready, image)
    assert tex.size == (20, 12)
    np.testing.assert_allclose(out[..., :3], image, rtol=1e-3)  # texture sampling at pixel centres
    # same version: no re-upload
    t = tex.texture
    assert tex.update(image, 1) is t


def test_non_finite_pixels_are_drawn_black(gpu_ready):
    image = np.ones((4, 4, 3), np.float32)
    image[1, 2] = np.nan
    image[2, 1] = np.inf
    out, _ = draw_and_read(gpu_ready, image)
    assert np.isfinite(out).all()
    assert out[1, 2, :3].max() == 0 and out[2, 1, :3].max() == 0
