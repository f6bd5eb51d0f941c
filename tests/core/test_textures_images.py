"""Image textures (``ilv_engine/textures/images.py``): storage, decode, and Cycles' image sampling.

The kernel is checked against the numpy oracle (``tests/core/oracles/textures.py``) in every
interpolation x extension for 8-bit sRGB, 8-bit Non-Color and float data, against the sRGB
formula, on hand-worked cases (row order, Clip, Mirror, 1 x 1, non-finite coordinates), and
once against Blender itself: ``Image.pixels`` order and a Cycles render of a textured plane.
"""
import os

import numpy as np
import pytest

from ilv_engine.textures.images import MISSING_RGBA, ImageTexture, decode_table, lookup
from tests.core.oracles import textures as oracle

INTERPOLATIONS = ("Closest", "Linear", "Cubic", "Smart")
EXTENSIONS = ("REPEAT", "EXTEND", "CLIP", "MIRROR")
# the decode reads the 256-entry table linearly between entries: within h^2 / 8 max|f''| =
# (1/255)^2 / 8 * 3.02 = 5.8e-6 of the sRGB formula, plus float32 rounding
DECODE_TOL = 1e-5


def _image(rng, kind, w=7, h=5):
    """(texture, oracle data, srgb) of a random w x h image of ``kind``."""
    if kind == "float":
        data = rng.uniform(-0.5, 4.0, (h, w, 4)).astype(np.float32)
        return ImageTexture.from_pixels("f", data.ravel(), w, h, is_float=True, srgb=True), data, False
    codes = rng.integers(0, 256, (h, w, 4), dtype=np.uint8)
    srgb = kind == "srgb"
    tex = ImageTexture.from_pixels(kind, codes.ravel().astype(np.float32) / 255.0, w, h, is_float=False, srgb=srgb)
    return tex, codes, srgb


def _coordinates(rng, w, h, n=4000):
    """Random coordinates over [-1.5, 2.5]^2 (every wrap of every extension) and pixel centres / edges."""
    uv = rng.uniform(-1.5, 2.5, (n, 2))
    i, j = np.meshgrid(np.arange(-w, 2 * w + 1), np.arange(-h, 2 * h + 1))
    centres = np.stack([(i.ravel() + 0.5) / w, (j.ravel() + 0.5) / h], axis=1)
    quarter = np.stack([(i.ravel() + 0.25) / w, (j.ravel() + 0.75) / h], axis=1)
    return np.concatenate([uv, centres, quarter]).astype(np.float32)


@pytest.mark.parametrize("kind", ["srgb", "noncolor", "float"])
@pytest.mark.parametrize("extension", EXTENSIONS)
@pytest.mark.parametrize("interpolation", INTERPOLATIONS)
def test_every_mode_matches_the_oracle(rng, kind, interpolation, extension):
    tex, data, srgb = _image(rng, kind)
    uv = _coordinates(rng, tex.width, tex.height)
    got = lookup(tex, uv, interpolation, extension)
    want = oracle.lookup(data, uv, interpolation, extension, srgb=srgb)
    assert got.shape == (len(uv), 4) and got.dtype == np.float32
    if kind == "float":
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
    else:
        np.testing.assert_allclose(got, want, rtol=0, atol=DECODE_TOL)
    if extension == "CLIP":
        outside = ((uv < -0.5) | (uv > 1.5)).any(axis=1)  # beyond every tap of the cubic spline
        assert outside.sum() > 100 and np.all(got[outside] == 0)


def test_the_oracle_is_not_the_kernel_by_accident(rng):
    """The modes differ from each other where they should (so the comparison above can fail)."""
    tex, _, _ = _image(rng, "float")
    uv = rng.uniform(0.1, 0.9, (500, 2)).astype(np.float32)
    a, b, c = (lookup(tex, uv, m) for m in ("Closest", "Linear", "Cubic"))
    assert np.abs(a - b).mean() > 0.1 and np.abs(b - c).mean() > 0.05
    np.testing.assert_array_equal(lookup(tex, uv, "Smart"), c)  # Smart is Cubic on Cycles' CPU


def test_srgb_and_non_color_decode_against_the_formula():
    codes = np.arange(256, dtype=np.uint8).reshape(16, 16)
    rgba = np.stack([codes, 255 - codes, codes, codes], axis=-1)
    pixels = rgba.ravel().astype(np.float32) / 255.0
    i, j = np.meshgrid(np.arange(16), np.arange(16))
    uv = np.stack([(i.ravel() + 0.5) / 16, (j.ravel() + 0.5) / 16], axis=1).astype(np.float32)
    values = rgba.reshape(-1, 4).astype(np.float64) / 255.0
    for srgb in (True, False):
        tex = ImageTexture.from_pixels("codes", pixels, 16, 16, is_float=False, srgb=srgb)
        assert tex.data.dtype == np.uint8 and np.array_equal(tex.data, rgba)  # the codes stored back exactly
        got = lookup(tex, uv, "Closest", "REPEAT")
        want = values.copy()
        if srgb:
            want[:, :3] = oracle.srgb_eotf(values[:, :3])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)  # table entries: float32 rounding only
        np.testing.assert_allclose(tex.lut, np.stack([oracle.srgb_eotf(np.arange(256) / 255.0)] * 3
                                                     + [np.arange(256) / 255.0]) if srgb
                                   else np.tile(np.arange(256) / 255.0, (4, 1)), rtol=0, atol=1e-7)
    # Linear interpolates the stored codes and decodes the result (Cycles' NODE_IMAGE_COMPRESS_AS_SRGB)
    two = np.array([[10, 10, 10, 255], [200, 200, 200, 255]], np.float32).ravel() / 255.0
    tex = ImageTexture.from_pixels("two", two, 2, 1, is_float=False, srgb=True)
    mid = lookup(tex, np.array([[0.5, 0.5]], np.float32), "Linear", "EXTEND")[0]
    after = oracle.srgb_eotf(105 / 255.0)
    before = (oracle.srgb_eotf(10 / 255.0) + oracle.srgb_eotf(200 / 255.0)) / 2
    assert abs(after - before) > 0.1
    np.testing.assert_allclose(mid[:3], after, atol=DECODE_TOL)
    assert mid[3] == pytest.approx(1.0)


def test_float_images_keep_their_values():
    px = np.array([[0.25, 2.0, -1.0, 0.5], [np.nan, 1.0, 1.0, 1.0], [1.0, np.inf, 0.0, 1.0], [3.0, 4.0, 5.0, 1.0]],
                  np.float32)
    tex = ImageTexture.from_pixels("hdr", px.ravel(), 2, 2, is_float=True, srgb=True)  # srgb: float is linear
    assert tex.is_float and tex.lut is None and tex.decode_mask == -1
    got = lookup(tex, np.array([[0.25, 0.25], [0.75, 0.25], [0.25, 0.75], [0.75, 0.75]], np.float32), "Closest")
    want = px.copy()
    want[1:3] = 0.0  # a pixel with a non-finite channel is (0, 0, 0, 0), as Cycles' loader makes it
    np.testing.assert_array_equal(got, want)
    assert np.isnan(px[1, 0])  # the caller's pixels are not changed
    direct = ImageTexture("direct", px.reshape(2, 2, 4))  # the constructor cleans a copy too
    assert np.isfinite(direct.data).all() and np.isnan(px[1, 0])


def test_row_zero_is_the_bottom_row():
    """Blender's Image.pixels order: the first pixel is the bottom-left one."""
    red, green, blue, white = (1, 0, 0, 1), (0, 1, 0, 1), (0, 0, 1, 1), (1, 1, 1, 1)
    px = np.array([red, green, blue, white], np.float32).ravel()  # bottom row: red, green; top: blue, white
    for is_float in (False, True):
        tex = ImageTexture.from_pixels("rows", px, 2, 2, is_float=is_float, srgb=True)
        got = lookup(tex, np.array([[0.25, 0.25], [0.75, 0.25], [0.25, 0.75], [0.75, 0.75]], np.float32), "Closest")
        np.testing.assert_allclose(got, [red, green, blue, white], atol=1e-6)


def test_clip_reads_zero_outside_the_image():
    """CLIP: pixels outside are (0, 0, 0, 0) (Cycles' ``read_clip``): Closest is zero outside [0, 1];
    Linear fades to zero over the half pixel beyond the border, Cubic over 1.5 pixels."""
    px = np.full((2, 2, 4), 0.8, np.float32)
    tex = ImageTexture.from_pixels("clip", px.ravel(), 2, 2, is_float=True, srgb=False)
    just = np.array([[-0.01, 0.5], [1.01, 0.5], [0.5, -0.01], [0.5, 1.01]], np.float32)
    assert np.all(lookup(tex, just, "Closest", "CLIP") == 0)
    np.testing.assert_allclose(lookup(tex, just, "Linear", "CLIP")[:, 0], 0.8 * (0.5 - 0.02), atol=1e-6)
    beyond = np.array([[-0.26, 0.5], [1.26, 0.5], [0.5, -0.26], [0.5, 1.26], [-3, -3], [7, 0.5]], np.float32)
    assert np.all(lookup(tex, beyond, "Linear", "CLIP") == 0)
    assert np.all(lookup(tex, beyond, "Cubic", "CLIP")[:4] > 0)  # the spline reaches 1.5 pixels out
    far = np.array([[-0.76, 0.5], [1.76, 0.5], [0.5, -0.76], [0.5, 1.76]], np.float32)
    assert np.all(lookup(tex, far, "Cubic", "CLIP") == 0)
    edge = lookup(tex, np.array([[0.0, 0.5], [0.0, 0.0]], np.float32), "Linear", "CLIP")
    np.testing.assert_allclose(edge[:, 0], [0.4, 0.2], atol=1e-6)  # half / a quarter of the weight inside
    np.testing.assert_allclose(lookup(tex, np.array([[0.0, 0.5]], np.float32), "Linear", "EXTEND")[0], 0.8,
                               atol=1e-6)


def test_mirror_and_repeat_wrap_as_cycles():
    px = np.array([[0.1, 0, 0, 1], [0.2, 0, 0, 1], [0.3, 0, 0, 1]], np.float32).ravel()  # 3 x 1
    tex = ImageTexture.from_pixels("strip", px, 3, 1, is_float=True, srgb=False)
    c = (np.arange(3) + 0.5) / 3
    u = np.array([1 + c[0], 1 + c[2], -c[0], -c[2], 2 + c[0], -1 - c[0]], np.float32)
    uv = np.stack([u, np.full_like(u, 0.5)], axis=1)
    np.testing.assert_allclose(lookup(tex, uv, "Closest", "MIRROR")[:, 0], [0.3, 0.1, 0.1, 0.3, 0.1, 0.3], atol=1e-7)
    np.testing.assert_allclose(lookup(tex, uv, "Closest", "REPEAT")[:, 0], [0.1, 0.3, 0.3, 0.1, 0.1, 0.3], atol=1e-7)
    np.testing.assert_allclose(lookup(tex, uv, "Closest", "EXTEND")[:, 0], [0.3, 0.3, 0.1, 0.1, 0.3, 0.1], atol=1e-7)
    # Linear across the mirrored edge: pixel 2 meets itself, so the value stays 0.3
    np.testing.assert_allclose(lookup(tex, np.array([[1.0, 0.5]], np.float32), "Linear", "MIRROR")[0, 0], 0.3,
                               atol=1e-6)
    np.testing.assert_allclose(lookup(tex, np.array([[1.0, 0.5]], np.float32), "Linear", "REPEAT")[0, 0], 0.2,
                               atol=1e-6)


def test_non_finite_coordinates_give_zero(rng):
    for kind in ("srgb", "float"):
        tex, _, _ = _image(rng, kind)
        bad = np.array([[np.nan, 0.5], [0.5, np.nan], [np.inf, 0.2], [0.2, -np.inf], [np.nan, np.nan]], np.float32)
        huge = np.array([[1e30, 0.5], [-1e30, -1e30], [3e9, 1e8]], np.float32)
        for m in INTERPOLATIONS:
            for e in EXTENSIONS:
                assert np.all(lookup(tex, bad, m, e) == 0)
                out = lookup(tex, huge, m, e)
                assert np.isfinite(out).all()


def test_a_one_pixel_image():
    colour = np.array([0.2, 0.4, 0.6, 0.8], np.float32)
    tex = ImageTexture.from_pixels("one", colour, 1, 1, is_float=True, srgb=False)
    uv = np.array([[0.5, 0.5], [0.01, 0.99], [-3.3, 7.7], [1.0, 0.0]], np.float32)
    for m in INTERPOLATIONS:
        for e in ("REPEAT", "EXTEND", "MIRROR"):
            np.testing.assert_allclose(lookup(tex, uv, m, e), np.tile(colour, (4, 1)), atol=1e-6)
        np.testing.assert_allclose(lookup(tex, uv[:1], m, "CLIP")[0], colour * (1.0 if m != "Cubic" and m != "Smart"
                                                                                 else (2 / 3) ** 2), atol=1e-6)
    missing = ImageTexture.constant("missing")
    assert missing.width == missing.height == 1
    np.testing.assert_allclose(lookup(missing, uv, "Cubic", "REPEAT"), np.tile(MISSING_RGBA, (4, 1)), atol=1e-6)


def test_mean_and_digest(rng):
    tex, codes, _ = _image(rng, "srgb", 33, 17)
    lut = decode_table(True).astype(np.float64)
    want = np.array([lut[c][codes[..., c]].mean() for c in range(4)])
    np.testing.assert_allclose(tex.mean, want, rtol=1e-6)
    ftex, data, _ = _image(rng, "float", 9, 4)
    np.testing.assert_allclose(ftex.mean, data.reshape(-1, 4).mean(axis=0), rtol=1e-5)
    px = codes.ravel().astype(np.float32) / 255.0
    same = ImageTexture.from_pixels("other name", px, 33, 17, is_float=False, srgb=True)
    assert same.digest == tex.digest and len(tex.digest) == 32
    assert ImageTexture.from_pixels("x", px, 33, 17, is_float=False, srgb=False).digest != tex.digest
    assert ImageTexture.from_pixels("x", px, 17, 33, is_float=False, srgb=True).digest != tex.digest
    assert ImageTexture.from_pixels("x", px, 33, 17, is_float=True, srgb=True).digest != tex.digest
    changed = px.copy()
    changed[5] = 1.0 - changed[5]
    assert ImageTexture.from_pixels("x", changed, 33, 17, is_float=False, srgb=True).digest != tex.digest


def test_channels_and_bad_input():
    grey = np.array([0.0, 1.0, 0.5, 0.25], np.float32)  # 2 x 2, one channel
    tex = ImageTexture.from_pixels("grey", grey, 2, 2, is_float=True, srgb=False)
    np.testing.assert_allclose(tex.data[..., 0], grey.reshape(2, 2))
    assert np.all(tex.data[..., 1] == tex.data[..., 0]) and np.all(tex.data[..., 3] == 1)
    rgb = ImageTexture.from_pixels("rgb", np.tile([1.0, 0.5, 0.0], 4).astype(np.float32), 2, 2, is_float=False,
                                   srgb=False)
    assert rgb.data[0, 0].tolist() == [255, 128, 0, 255]
    with pytest.raises(ValueError, match="do not make 3 x 2 pixels"):
        ImageTexture.from_pixels("bad", np.zeros(7, np.float32), 3, 2, is_float=False, srgb=True)
    with pytest.raises(ValueError, match="0 x 0"):
        ImageTexture.from_pixels("empty", np.zeros(0, np.float32), 0, 0, is_float=False, srgb=True)
    with pytest.raises(ValueError, match="interpolation"):
        lookup(tex, np.zeros((1, 2), np.float32), "Bicubic")
    with pytest.raises(ValueError, match="extension"):
        lookup(tex, np.zeros((1, 2), np.float32), "Linear", "WRAP")
    with pytest.raises(ValueError, match="coordinates"):
        lookup(tex, np.zeros(4, np.float32))
    assert lookup(tex, np.zeros((0, 2), np.float32)).shape == (0, 4)
    uv3 = np.array([[0.3, 0.6, 9.0], [0.9, 0.1, -2.0]])  # (n, 3) float64 vectors: the first two columns
    np.testing.assert_array_equal(lookup(tex, uv3, "Linear"), lookup(tex, uv3[:, :2].astype(np.float32), "Linear"))


# --- against Blender ---------------------------------------------------------------------------

def _textured_plane(bpy, image, size, lo, hi):
    """A 2 x 2 plane whose UVs run (lo, lo) -> (hi, hi) from corner (-1, -1) to (1, 1), emitting the
    image (Emission 1, so a camera ray sees the texture's value), under an orthographic camera
    that frames it exactly at size x size pixels; black world; Cycles 1 sample, a 0.01 px box filter."""
    mesh = bpy.data.meshes.new("plane")
    mesh.from_pydata([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [], [(0, 1, 2, 3)])
    uv_layer = mesh.uv_layers.new(name="UVMap")
    for loop in mesh.loops:
        x, y, _ = mesh.vertices[loop.vertex_index].co
        uv_layer.data[loop.index].uv = (lo + (x + 1) / 2 * (hi - lo), lo + (y + 1) / 2 * (hi - lo))
    obj = bpy.data.objects.new("plane", mesh)
    scene = bpy.context.scene
    scene.collection.objects.link(obj)
    mat = bpy.data.materials.new("textured")
    if bpy.app.version < (5, 0, 0):  # always on (and deprecated) from 5.0
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    emit = nodes.new("ShaderNodeEmission")
    node = nodes.new("ShaderNodeTexImage")
    node.image = image
    links.new(node.outputs["Color"], emit.inputs["Color"])
    links.new(emit.outputs["Emission"], out.inputs["Surface"])
    mesh.materials.append(mat)
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = 2.0
    cam.location = (0, 0, 5)
    scene.collection.objects.link(cam)
    scene.camera = cam
    world = bpy.data.worlds.new("black")
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0, 0, 0, 1)
    scene.world = world
    scene.render.engine = "CYCLES"
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.cycles.device = "CPU"
    scene.cycles.samples = 1
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.use_denoising = False
    scene.cycles.pixel_filter_type = "BOX"
    scene.cycles.filter_width = 0.01
    scene.view_settings.view_transform = "Standard"
    return scene, node


def test_blender_pixels_order_and_a_cycles_render(factory, tmp_path):
    """Image.pixels starts at the bottom-left pixel, and Cycles renders a plane textured with
    the image as ``lookup`` predicts (Closest, Linear, Cubic; the EXR read in file order, top first)."""
    from ilv_engine.imageio import read_rgb

    bpy = factory
    w, h = 4, 3
    rng = np.random.default_rng(7)
    codes = rng.integers(0, 256, (h, w, 4))
    codes[..., 3] = 255
    image = bpy.data.images.new("tex", w, h, alpha=True)
    assert not image.is_float and image.colorspace_settings.name == "sRGB"
    image.pixels.foreach_set((codes.ravel() / 255.0).astype(np.float32))
    image.update()
    px = np.empty(w * h * 4, np.float32)
    image.pixels.foreach_get(px)
    tex = ImageTexture.from_pixels("tex", px, w, h, is_float=False, srgb=True)
    assert np.array_equal(tex.data, codes)
    # a float image in the sRGB colour space (a 16-bit PNG) reads back scene linear: from_pixels
    # ignores ``srgb`` for float pixels
    settings = bpy.context.scene.render.image_settings
    settings.file_format, settings.color_depth, settings.color_mode = "PNG", "16", "RGBA"
    bpy.context.scene.view_settings.view_transform = "Standard"  # (save_render applies it)
    image.save_render(os.path.join(str(tmp_path), "sixteen.png"))
    sixteen = bpy.data.images.load(os.path.join(str(tmp_path), "sixteen.png"))
    assert sixteen.is_float and sixteen.colorspace_settings.name == "sRGB"
    linear = np.empty(w * h * 4, np.float32)
    sixteen.pixels.foreach_get(linear)
    ftex = ImageTexture.from_pixels("sixteen", linear, w, h, is_float=True, srgb=True)
    np.testing.assert_allclose(ftex.data[..., :3], tex.lut[0][codes[..., :3]], atol=1e-4)
    size, lo, hi = 48, -0.25, 1.25  # a border around the image: the extensions are seen too
    scene, node = _textured_plane(bpy, image, size, lo, hi)
    centres = lo + (np.arange(size) + 0.5) / size * (hi - lo)
    uu, vv = np.meshgrid(centres, centres)  # row r of the grid: v of the r-th row from the bottom
    uv = np.stack([uu.ravel(), vv.ravel()], axis=1).astype(np.float32)
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.use_file_extension = False
    # the box filter jitters a sample by < 0.005 px = 1.6e-4 in uv: 6e-4 texel, so Linear / Cubic
    # values move by < 1e-3 (Closest: texel edges fall between pixel centres)
    for interpolation, extension, tol in (("Closest", "EXTEND", 1e-5), ("Closest", "CLIP", 1e-5),
                                          ("Linear", "CLIP", 2e-3), ("Linear", "MIRROR", 2e-3),
                                          ("Cubic", "CLIP", 2e-3), ("Cubic", "REPEAT", 2e-3)):
        node.interpolation = interpolation
        node.extension = extension
        path = os.path.join(str(tmp_path), f"{interpolation}_{extension}.exr")
        scene.render.filepath = path
        bpy.ops.render.render(write_still=True)
        render = read_rgb(path)[::-1]  # the file's first row is the top: flip to bottom-first
        want = lookup(tex, uv, interpolation, extension)[:, :3].reshape(size, size, 3)
        err = np.abs(render - want).max()
        assert err < tol, f"{interpolation} {extension}: max |Cycles - lookup| = {err:.2e}"
        if extension == "CLIP" and interpolation != "Cubic":  # zero beyond half a texel (the spline: 1.5)
            assert np.all(render[:2] == 0) and np.all(render[:, -4:] == 0) and render[8:40, 8:40].max(axis=-1).min() > 0
        if interpolation == "Closest" and extension == "EXTEND":
            # the image's first pixel is at the bottom-left of the image's square in the render
            first = np.argmin(np.abs(centres - 0.5 / w))
            np.testing.assert_allclose(render[first, first], tex.lut[:3, codes[0, 0, :3]].diagonal(), atol=1e-5)
            assert np.abs(render[first, first] - render[-1 - first, first]).max() > 1e-3  # the top differs
