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


def shader_material(name, shader="ShaderNodeBsdfPrincipled"):
    """A material made of one shader node (bl_idname) linked to the Material Output's Surface."""
    mat = bpy.data.materials.new(name)
    _enable_nodes(mat)
    tree = mat.node_tree
    tree.nodes.clear()
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    out.location = (300, 0)
    out.is_active_output = True
    node = tree.nodes.new(shader)
    node.location = (0, 0)
    tree.links.new(node.outputs[0], out.inputs["Surface"])
    return mat


def principled(name, base_color, roughness=0.5, metallic=0.0, specular_ior_level=0.0,
               transmission=0.0, ior=1.5, emission=(0.0, 0.0, 0.0), emission_strength=0.0):
    """A material made of one Principled BSDF linked to the Material Output.

    specular_ior_level 0 with metallic 0 and transmission 0 is a pure Lambertian
    diffuse (the roughness is then irrelevant).
    """
    mat = shader_material(name, "ShaderNodeBsdfPrincipled")
    bsdf = bsdf_of(mat)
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


def _face_flags(flags, n_faces):
    """One boolean per face from one flag or a sequence of them."""
    return np.broadcast_to(np.asarray(flags, dtype=bool), (n_faces,)).copy()


def mesh_object(name, verts, faces, material, smooth=False, scene=None, uv=None, uv_name="UVMap"):
    """A mesh object linked to the scene's collection.

    verts: (n, 3) floats. faces: either an (m, k) integer array (all faces with
    k corners, e.g. triangles, built with foreach_set, fast for millions of
    triangles) or a list of index sequences (any sizes, from_pydata).
    smooth: one flag for every face or one per face. uv: optional (corners, 2)
    texture coordinates of every face corner in the order of faces, stored as
    the UV map uv_name (the active and render-active one).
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
        mesh.polygons.foreach_set("use_smooth", _face_flags(smooth, n_faces))
        mesh.update(calc_edges=True)
        mesh.validate(verbose=False)
    else:
        mesh.from_pydata(verts.tolist(), [], [list(map(int, f)) for f in faces])
        n_faces = len(mesh.polygons)
        mesh.polygons.foreach_set("use_smooth", _face_flags(smooth, n_faces))
        mesh.update(calc_edges=True)
    if uv is not None:
        uv = np.ascontiguousarray(uv, dtype=np.float32).reshape(-1, 2)
        if len(uv) != len(mesh.loops):
            raise ValueError(f"{name}: {len(uv)} texture coordinates for {len(mesh.loops)} face corners")
        layer = mesh.uv_layers.new(name=uv_name)
        layer.uv.foreach_set("vector", uv.ravel())
        mesh.uv_layers.active = layer
        layer.active_render = True
    if material is not None:
        mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    scene.collection.objects.link(obj)
    return obj


def shape_object(name, shape, material, smooth=False, scene=None):
    """A mesh object of a ``shapes.Shape`` (vertices, faces, corner texture coordinates)."""
    return mesh_object(name, shape.verts, shape.faces, material, smooth=smooth, scene=scene, uv=shape.uv)


def triangle_count(obj):
    """Number of triangles of a mesh object after triangulation."""
    mesh = obj.data
    mesh.calc_loop_triangles()
    return len(mesh.loop_triangles)


def _world_tree(scene):
    """The scene's world (a new one named "World" if it has none) with an empty node tree."""
    world = scene.world or bpy.data.worlds.new("World")
    _enable_nodes(world)
    world.node_tree.nodes.clear()
    scene.world = world
    return world, world.node_tree


def _background(tree, color, strength):
    out = tree.nodes.new("ShaderNodeOutputWorld")
    out.location = (300, 0)
    bg = tree.nodes.new("ShaderNodeBackground")
    bg.inputs["Color"].default_value = (float(color[0]), float(color[1]), float(color[2]), 1.0)
    bg.inputs["Strength"].default_value = float(strength)
    tree.links.new(bg.outputs["Background"], out.inputs["Surface"])
    return bg


def set_world_color(scene, color, strength=1.0):
    """A node world whose Background is a constant colour: a uniform environment light."""
    world, tree = _world_tree(scene)
    _background(tree, color, strength)
    world.color = tuple(float(c) * float(strength) for c in color[:3])  # the viewport's colour
    return world


def set_world_black(scene):
    """A node world whose Background is black (strength 1): no environment light."""
    return set_world_color(scene, (0.0, 0.0, 0.0))


def studio_light_path(name):
    """Path of one of the HDRIs Blender ships (``datafiles/studiolights/world/<name>.exr``: city,
    courtyard, forest, interior, night, studio, sunrise, sunset), or None if it is not there."""
    folder = bpy.utils.system_resource("DATAFILES", path="studiolights/world")
    path = os.path.join(folder, name + ".exr") if folder else ""
    return path if os.path.isfile(path) else None


def set_world_hdri(scene, name, strength=1.0, rotation_z_deg=0.0, fallback=(0.05, 0.05, 0.05)):
    """An image world: Texture Coordinate (Generated) -> Mapping (a turn about Z) -> Environment
    Texture of Blender's bundled HDRI ``name`` -> Background. The image is packed into the file, so
    the .blend keeps it wherever it is opened. Without the file: a constant fallback colour, said."""
    path = studio_light_path(name)
    if path is None:
        print(f"sample_scenes: Blender's HDRI {name!r} is missing here; the world is a constant colour")
        return set_world_color(scene, fallback, strength)
    image = bpy.data.images.load(path, check_existing=True)
    image.pack()
    world, tree = _world_tree(scene)
    bg = _background(tree, (1.0, 1.0, 1.0), strength)
    env = tree.nodes.new("ShaderNodeTexEnvironment")
    env.location = (-300, 0)
    env.image = image
    mapping = tree.nodes.new("ShaderNodeMapping")
    mapping.location = (-500, 0)
    mapping.vector_type = "POINT"
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, math.radians(rotation_z_deg))
    coords = tree.nodes.new("ShaderNodeTexCoord")
    coords.location = (-700, 0)
    tree.links.new(coords.outputs["Generated"], mapping.inputs["Vector"])
    tree.links.new(mapping.outputs["Vector"], env.inputs["Vector"])
    tree.links.new(env.outputs["Color"], bg.inputs["Color"])
    w, h = image.size
    px = np.empty(w * h * image.channels, dtype=np.float32)
    image.pixels.foreach_get(px)
    mean = px.reshape(-1, image.channels)[:, :3].mean(axis=0)
    world.color = tuple(float(c) * float(strength) for c in mean)  # the viewport's colour
    return world


# --- images and texture nodes -------------------------------------------------

def packed_image(name, pixels, non_color=False):
    """A byte image of ``pixels`` ((H, W, 4) floats, row 0 at the bottom, see textures.py) packed
    into the file (as PNG); non_color=True for data (roughness, height, normal maps)."""
    pixels = np.ascontiguousarray(pixels, dtype=np.float32)
    height, width = pixels.shape[:2]
    image = bpy.data.images.new(name, width, height, alpha=True)
    image.colorspace_settings.name = "Non-Color" if non_color else "sRGB"
    image.pixels.foreach_set(pixels.ravel())
    image.pack()
    return image


def output_socket(node, identifier):
    """A node's output socket by identifier (names repeat: the Mix node has three "Result")."""
    return next(s for s in node.outputs if s.identifier == identifier)


def input_socket(node, identifier):
    """A node's input socket by identifier (the Mix node has "A_Float", "A_Color", "A_Vector")."""
    return next(s for s in node.inputs if s.identifier == identifier)


def bsdf_of(mat):
    """The shader node linked to the material output's Surface."""
    out = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    return out.inputs["Surface"].links[0].from_node


def image_node(mat, image, to=None, output="Color", location=(-400, 0), interpolation="Linear"):
    """An Image Texture node of ``image`` in the material (its default UV map), its ``output``
    linked to the socket ``to`` when given."""
    node = mat.node_tree.nodes.new("ShaderNodeTexImage")
    node.image = image
    node.interpolation = interpolation
    node.extension = "REPEAT"
    node.location = location
    if to is not None:
        mat.node_tree.links.new(node.outputs[output], to)
    return node


def normal_mapped(mat, image, strength=1.0, location=(-400, -400)):
    """Image Texture (a tangent-space normal map, Non-Color) -> Normal Map -> the BSDF's Normal."""
    tree = mat.node_tree
    nmap = tree.nodes.new("ShaderNodeNormalMap")
    nmap.space = "TANGENT"
    nmap.location = (location[0] + 250, location[1])
    nmap.inputs["Strength"].default_value = float(strength)
    image_node(mat, image, to=nmap.inputs["Color"], location=location)
    tree.links.new(nmap.outputs["Normal"], bsdf_of(mat).inputs["Normal"])
    return nmap


def bump_mapped(mat, image, strength=1.0, distance=0.01, location=(-400, -400)):
    """Image Texture (a height map, Non-Color) -> Bump -> the BSDF's Normal."""
    tree = mat.node_tree
    bump = tree.nodes.new("ShaderNodeBump")
    bump.location = (location[0] + 250, location[1])
    bump.inputs["Strength"].default_value = float(strength)
    bump.inputs["Distance"].default_value = float(distance)
    image_node(mat, image, to=bump.inputs["Height"], location=location)
    tree.links.new(bump.outputs["Normal"], bsdf_of(mat).inputs["Normal"])
    return bump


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
