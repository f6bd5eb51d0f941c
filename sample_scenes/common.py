"""Helpers shared by the sample-scene builders.

Only API present in every Blender from 4.2 to 5.0 is used here, so the builders
can be run by whichever Blender will read the resulting .blend (a file saved by
5.0 does not open in 4.x).
"""
import argparse
import math
import os
import sys

import bpy
import numpy as np
from mathutils import Matrix, Vector

# Material.use_nodes / World.use_nodes are deprecated (always on) from 5.0;
# 4.2-4.5 still need them switched on.
_NEEDS_USE_NODES = bpy.app.version < (5, 0, 0)


def reset():
    """Blender's factory state with no data, then one empty scene named "Scene"."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.data.scenes.get("Scene")
    if scene is None:
        scene = bpy.data.scenes.new("Scene")
    for other in list(bpy.data.scenes):
        if other is not scene:
            bpy.data.scenes.remove(other)
    window = getattr(bpy.context, "window", None)
    if window is not None and window.scene is not scene:
        window.scene = scene
    return scene


def _enable_nodes(idblock):
    if _NEEDS_USE_NODES:
        idblock.use_nodes = True


def principled(name, base_color, roughness=0.5, metallic=0.0, specular_ior_level=0.0,
               transmission=0.0, ior=1.5, emission=(0.0, 0.0, 0.0), emission_strength=0.0):
    """A material made of one Principled BSDF linked to the Material Output.

    specular_ior_level 0 with metallic 0 and transmission 0 is a pure Lambertian
    diffuse (the roughness is then irrelevant).
    """
    mat = bpy.data.materials.new(name)
    _enable_nodes(mat)
    tree = mat.node_tree
    tree.nodes.clear()
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    out.location = (300, 0)
    out.is_active_output = True
    bsdf = tree.nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.location = (0, 0)
    rgba = (float(base_color[0]), float(base_color[1]), float(base_color[2]), 1.0)
    inputs = bsdf.inputs
    inputs["Base Color"].default_value = rgba
    inputs["Roughness"].default_value = float(roughness)
    inputs["Metallic"].default_value = float(metallic)
    inputs["Specular IOR Level"].default_value = float(specular_ior_level)
    inputs["Transmission Weight"].default_value = float(transmission)
    inputs["IOR"].default_value = float(ior)
    inputs["Emission Color"].default_value = (float(emission[0]), float(emission[1]),
                                              float(emission[2]), 1.0)
    inputs["Emission Strength"].default_value = float(emission_strength)
    tree.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    mat.diffuse_color = rgba  # the viewport's Solid colour
    mat.roughness = float(roughness)
    mat.metallic = float(metallic)
    return mat


def diffuse(name, base_color):
    """Pure Lambertian Principled material."""
    return principled(name, base_color, roughness=0.5, specular_ior_level=0.0)


def glass(name="Glass", ior=1.5):
    """Smooth clear glass: transmission 1, roughness 0, white, IOR 1.5."""
    return principled(name, (1.0, 1.0, 1.0), roughness=0.0, specular_ior_level=0.5,
                      transmission=1.0, ior=ior)


def mesh_object(name, verts, faces, material, smooth=False, scene=None):
    """A mesh object linked to the scene's collection.

    verts: (n, 3) floats. faces: either an (m, k) integer array (all faces with
    k corners, e.g. triangles, built with foreach_set, fast for millions of
    triangles) or a list of index sequences (any sizes, from_pydata).
    """
    scene = scene or bpy.context.scene
    mesh = bpy.data.meshes.new(name)
    verts = np.ascontiguousarray(verts, dtype=np.float32).reshape(-1, 3)
    if isinstance(faces, np.ndarray) and faces.ndim == 2:
        faces = np.ascontiguousarray(faces, dtype=np.int32)
        n_faces, k = faces.shape
        mesh.vertices.add(len(verts))
        mesh.vertices.foreach_set("co", verts.ravel())
        mesh.loops.add(n_faces * k)
        mesh.loops.foreach_set("vertex_index", faces.ravel())
        mesh.polygons.add(n_faces)
        mesh.polygons.foreach_set("loop_start", np.arange(0, n_faces * k, k, dtype=np.int32))
        # Always set: since Blender 4.1 a face without the sharp_face attribute is smooth.
        mesh.polygons.foreach_set("use_smooth", np.full(n_faces, bool(smooth)))
        mesh.update(calc_edges=True)
        mesh.validate(verbose=False)
    else:
        mesh.from_pydata(verts.tolist(), [], [list(map(int, f)) for f in faces])
        mesh.polygons.foreach_set("use_smooth", np.full(len(mesh.polygons), bool(smooth)))
        mesh.update(calc_edges=True)
    if material is not None:
        mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    scene.collection.objects.link(obj)
    return obj


def triangle_count(obj):
    """Number of triangles of a mesh object after triangulation."""
    mesh = obj.data
    mesh.calc_loop_triangles()
    return len(mesh.loop_triangles)


def set_world_black(scene):
    """A node world whose Background is black (strength 1): no environment light."""
    world = bpy.data.worlds.new("World")
    _enable_nodes(world)
    tree = world.node_tree
    tree.nodes.clear()
    out = tree.nodes.new("ShaderNodeOutputWorld")
    out.location = (300, 0)
    bg = tree.nodes.new("ShaderNodeBackground")
    bg.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    bg.inputs["Strength"].default_value = 1.0
    tree.links.new(bg.outputs["Background"], out.inputs["Surface"])
    world.color = (0.0, 0.0, 0.0)
    scene.world = world
    return world


def set_render_settings(scene, resolution=(512, 512), samples=64):
    """Cycles on the CPU as an accuracy reference: no adaptive sampling, no
    denoising, no clamping, no glossy blur (caustics are kept sharp)."""
    scene.render.engine = "CYCLES"
    scene.render.resolution_x = int(resolution[0])
    scene.render.resolution_y = int(resolution[1])
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    cy = scene.cycles
    cy.device = "CPU"
    cy.samples = int(samples)
    cy.use_adaptive_sampling = False
    cy.use_denoising = False
    cy.max_bounces = 12
    cy.diffuse_bounces = 4
    cy.glossy_bounces = 4
    cy.transmission_bounces = 12
    cy.transparent_max_bounces = 8
    cy.sample_clamp_direct = 0.0
    cy.sample_clamp_indirect = 0.0
    cy.blur_glossy = 0.0
    cy.caustics_reflective = True
    cy.caustics_refractive = True
    # Cycles' film_exposure is a linear brightness *scale* (default 1.0; 0 renders
    # black); "no exposure change" is scale 1 here and 0 stops in view_settings.
    cy.film_exposure = 1.0
    # pixel filter: Blackman-Harris, width 1.5 (Cycles' defaults, left as they are)
    vs = scene.view_settings
    vs.view_transform = "Standard"
    vs.look = "None"
    vs.exposure = 0.0
    vs.gamma = 1.0
    set_world_black(scene)
    return scene


def look_at_matrix(location, look_at, up_axis=(0.0, 0.0, 1.0)):
    """World matrix of a Blender camera (looks down its -Z, +Y up) at location."""
    loc = Vector(location)
    forward = (Vector(look_at) - loc).normalized()
    up = Vector(up_axis).normalized()
    right = forward.cross(up)
    if right.length < 1e-8:
        raise ValueError("up_axis is parallel to the view direction")
    right.normalize()
    true_up = right.cross(forward)
    rot = Matrix((right, true_up, -forward)).transposed()  # columns: x, y, z axes
    mat = rot.to_4x4()
    mat.translation = loc
    return mat


def camera(name, location, look_at, up_axis=(0.0, 0.0, 1.0), fov_deg=45.0, scene=None):
    """The scene camera at location looking at look_at, with fov_deg across the
    larger image side (sensor_fit AUTO)."""
    scene = scene or bpy.context.scene
    cam = bpy.data.cameras.new(name)
    cam.type = "PERSP"
    cam.sensor_fit = "AUTO"
    cam.angle = math.radians(fov_deg)
    cam.clip_start = 0.01
    cam.clip_end = 1000.0
    obj = bpy.data.objects.new(name, cam)
    scene.collection.objects.link(obj)
    obj.matrix_world = look_at_matrix(location, look_at, up_axis)
    scene.camera = obj
    return obj


def save(path):
    """Save the current file as a .blend at path (folders are created)."""
    path = os.path.abspath(path)
    folder = os.path.dirname(path)
    if folder:
        os.makedirs(folder, exist_ok=True)
    bpy.ops.wm.save_as_mainfile(filepath=path, check_existing=False)
    return path


def script_args(argv=None):
    """The script's own arguments: after "--" (blender -b --python X -- ARGS),
    else everything after the script name (python X ARGS)."""
    argv = list(sys.argv if argv is None else argv)
    if "--" in argv:
        return argv[argv.index("--") + 1:]
    return argv[1:]


def main(build, argv=None, description=None, add_arguments=None):
    """Command line of every builder: OUT.blend [--resolution W H] [--samples N].

    add_arguments(parser) may add options; it returns the names of those that
    are passed on to build() as keyword arguments."""
    parser = argparse.ArgumentParser(description=description,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", help="path of the .blend to write")
    parser.add_argument("--resolution", type=int, nargs=2, default=(512, 512), metavar=("W", "H"))
    parser.add_argument("--samples", type=int, default=None, help="Cycles samples (default 64)")
    extra = list(add_arguments(parser) or ()) if add_arguments else []
    args = parser.parse_args(script_args(argv))
    kwargs = {key: getattr(args, key) for key in extra if getattr(args, key) is not None}
    scene = build(resolution=tuple(args.resolution), **kwargs)
    if args.samples is not None:
        scene.cycles.samples = args.samples
    path = save(args.out)
    print("saved", path)
    return path
