"""The image world's orientation against Cycles: ``Environment.radiance`` along camera rays equals
what Cycles renders for a world of an Environment Texture (the equirectangular convention, the
Background strength, the Mapping node's rotation)."""
import math

import numpy as np
import pytest

from ilv_engine.blender.reference import render_cycles
from ilv_engine.camera import generate_rays, inverse4
from ilv_engine.environment import Environment
from ilv_engine.imageio import read_rgb, write_exr
from ilv_engine.scene import Camera
from ilv_engine.textures.images import ImageTexture

W, H = 64, 32
# the cube's six faces: (direction the camera looks at, its up vector)
VIEWS = [((1, 0, 0), (0, 0, 1)), ((-1, 0, 0), (0, 0, 1)), ((0, 1, 0), (0, 0, 1)), ((0, -1, 0), (0, 0, 1)),
         ((0, 0, 1), (0, 1, 0)), ((0, 0, -1), (0, 1, 0))]
SIZE = 12
JITTER = 0.005  # half Cycles' smallest pixel filter width, in pixels


def map_pixels():
    """(H, W, 4), row 0 = bottom: R grows along u, G along v, B codes the quadrant (distinct per
    quadrant, so a mirrored or shifted map cannot match)."""
    x = (np.arange(W) + 0.5) / W
    y = (np.arange(H) + 0.5) / H
    px = np.ones((H, W, 4), np.float32)
    px[..., 0] = x[None, :]
    px[..., 1] = y[:, None]
    quad = (x[None, :] >= 0.5).astype(np.float32) + 2 * (y[:, None] >= 0.5)
    px[..., 2] = 0.1 + 0.3 * quad
    return px


def euler_xyz(rx, ry, rz):
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    mx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    my = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    mz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return mz @ my @ mx


def build_world(bpy, image, strength, rotation_euler):
    world = bpy.data.worlds.new("HDRI")
    bpy.context.scene.world = world
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    nodes, links = world.node_tree.nodes, world.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputWorld")
    bg = nodes.new("ShaderNodeBackground")
    bg.inputs["Strength"].default_value = strength
    env = nodes.new("ShaderNodeTexEnvironment")
    env.image = image
    links.new(env.outputs["Color"], bg.inputs["Color"])
    links.new(bg.outputs["Background"], out.inputs["Surface"])
    if rotation_euler is not None:
        coord = nodes.new("ShaderNodeTexCoord")
        mapping = nodes.new("ShaderNodeMapping")
        mapping.inputs["Rotation"].default_value = rotation_euler
        links.new(coord.outputs["Generated"], mapping.inputs["Vector"])
        links.new(mapping.outputs["Vector"], env.inputs["Vector"])


@pytest.mark.parametrize("strength,rotation,views", [(1.0, None, VIEWS), (2.0, (0.0, 0.0, math.pi / 2), VIEWS[::2]),
                                                     (1.0, (0.3, -0.5, 1.1), VIEWS[1::2])])
def test_environment_matches_cycles(factory, tmp_path, strength, rotation, views):
    """Six views cover the sphere without a rotation; three (every other face) with each rotation."""
    bpy = factory
    from mathutils import Matrix  # noqa: PLC0415

    px = map_pixels()
    # written by our own EXR writer (top row first) and loaded as a file, as a user's HDRI is
    # (bpy's images.new(float_buffer=True) + save() writes sRGB-encoded values into the EXR)
    write_exr(str(tmp_path / "map.exr"), px[::-1])
    image = bpy.data.images.load(str(tmp_path / "map.exr"))
    image.colorspace_settings.name = "Linear Rec.709"
    loaded = np.empty(W * H * 4, np.float32)
    image.pixels.foreach_get(loaded)
    np.testing.assert_allclose(loaded.reshape(H, W, 4), px, atol=1e-6)  # row 0 = the bottom, as ImageTexture
    scene = bpy.context.scene
    scene.render.resolution_x = scene.render.resolution_y = SIZE
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    scene.render.film_transparent = False
    scene.cycles.pixel_filter_type = "BOX"
    scene.cycles.filter_width = 0.01  # every sample through the pixel centre
    build_world(bpy, image, strength, rotation)
    cam_data = bpy.data.cameras.new("Cam")
    cam_data.lens_unit = "FOV"
    cam_data.angle = math.radians(90.0)
    cam = bpy.data.objects.new("Cam", cam_data)
    scene.collection.objects.link(cam)
    scene.camera = cam

    rot = np.eye(3) if rotation is None else euler_xyz(*rotation)
    tex = ImageTexture.from_pixels("map", px.ravel(), W, H, is_float=True, srgb=False)
    env = Environment.equirect(tex, strength, rotation=rot)
    yy, xx = np.mgrid[0:SIZE, 0:SIZE]
    for k, (look, up) in enumerate(views):
        view = Camera.look_at((0, 0, 0), look, up=up, fov_deg=90.0, width=SIZE, height=SIZE)
        cam.matrix_world = Matrix(inverse4(view.view_matrix).tolist())  # the camera looks down its -Z
        bpy.context.view_layer.update()
        ref = _render(scene, tmp_path / f"view{k}.exr")
        # Cycles' samples lie within the 0.01-pixel filter around the centre: ours over that box
        # bounds them (it matters only where the map jumps: the seam and the quadrant edges)
        ours = []
        for ox, oy in ((0, 0), (-JITTER, -JITTER), (-JITTER, JITTER), (JITTER, -JITTER), (JITTER, JITTER)):
            _, d = generate_rays(view, xx.ravel() + 0.5 + ox, yy.ravel() + 0.5 + oy)
            ours.append(env.radiance(d).reshape(SIZE, SIZE, 3))
        ours = np.stack(ours)
        np.testing.assert_allclose(ours[0], ref, atol=0.05, err_msg=f"view {look}")
        assert (ref >= ours.min(axis=0) - 1e-3).all() and (ref <= ours.max(axis=0) + 1e-3).all(), f"view {look}"
        assert np.median(np.abs(ours[0] - ref)) < 1e-4, f"view {look}"


def _render(scene, path):
    render_cycles(scene, str(path), samples=1)
    return read_rgb(str(path))
