"""Finding 5 of issue 19: what the exporter leaves out is said, once per kind, never dropped silently.

In-process (the ``addon`` and ``factory`` fixtures): nothing here hangs or crashes, the fault is a
missing message. Each scene is tiny; one F12 (a 16 px Cornell box through ``render_final`` with a
stand-in engine) checks that the messages reach Blender's report.
"""
import numpy as np
import pytest

from ilv_engine.blender import export, final_render

import sample_scenes
from blender_util import StandInEngine, fast_settings


def _export(bpy):
    return export.export_scene(bpy.context.evaluated_depsgraph_get(), camera=False)


def _left_out(model, words):
    """The messages that contain every one of ``words``."""
    return [m for m in model.messages if all(w in m for w in words)]


def _hair_curves(bpy, name, data=None):
    data = data or bpy.data.hair_curves.new(name + "Data")
    if not len(data.curves):
        data.add_curves([4, 4])
    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _particle_hair(obj, name="Fur"):
    mod = obj.modifiers.new(name, "PARTICLE_SYSTEM")
    settings = mod.particle_system.settings
    settings.type, settings.count, settings.hair_length = "HAIR", 20, 0.2
    mod.particle_system.name = name
    return mod


def _material(bpy, name, volume=True, surface=True, displacement=False):
    """A material with a Principled BSDF on Surface (``surface``), a Principled Volume on Volume
    (``volume``) and a Noise Texture on Displacement (``displacement``)."""
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    out = next(n for n in nodes if n.type == "OUTPUT_MATERIAL")
    bsdf = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")
    if not surface:
        nodes.remove(bsdf)
    if volume:
        links.new(nodes.new("ShaderNodeVolumePrincipled").outputs[0], out.inputs["Volume"])
    if displacement:
        links.new(nodes.new("ShaderNodeTexNoise").outputs[0], out.inputs["Displacement"])
    return mat


def test_hair_objects_and_particle_hair_are_named_once_in_the_render_report(addon, factory):
    """Finding 5: hair Curves objects and particle hair vanished without a word. Expected: one
    warning per kind in the F12 report naming each object once ("2 hair objects ('HairA', 'HairB')
    are not rendered: ..."), the rest of the scene rendered, the image finite."""
    bpy = factory
    scene = fast_settings(sample_scenes.build("cornell_box_1", resolution=(16, 16)))
    shared = _hair_curves(bpy, "HairA").data
    _hair_curves(bpy, "HairB", shared)            # linked duplicates: each named once
    emitter = next(o for o in scene.objects if o.type == "MESH")
    _particle_hair(emitter)
    engine = StandInEngine()
    final_render.render_final(engine, bpy.context.evaluated_depsgraph_get())
    warnings = [m for level, m in engine.reports if level == {"WARNING"}]
    hair = [m for m in warnings if "hair objects" in m]
    assert hair == ["ILV Preview: 2 hair objects ('HairA', 'HairB') are not rendered: hair curves are not supported"]
    particles = [m for m in warnings if "particle hair" in m]
    assert len(particles) == 1 and f"'{emitter.name} > Fur'" in particles[0] and "not rendered" in particles[0]
    rgba = engine.results[0].layers[0].passes["Combined"].rect
    assert np.isfinite(rgba).all() and rgba[:, :3].mean() > 0.02


def test_particle_hair_is_reported_as_cycles_would_render_it(addon, factory):
    """Finding 5: the particle hair message names only systems that Cycles would render (the
    modifier enabled for that depsgraph's mode; an emitter that is not shown still shows its hair),
    and a depsgraph with none says nothing."""
    bpy = factory
    bpy.ops.mesh.primitive_cube_add()
    emitter = bpy.context.object
    mod = _particle_hair(emitter)
    assert len(_left_out(_export(bpy), ["particle hair", "Fur"])) == 1
    emitter.show_instancer_for_viewport = False
    model = _export(bpy)
    assert len(_left_out(model, ["particle hair", "Fur"])) == 1 and model.triangle_count == 0
    mod.show_viewport = False
    assert not _left_out(_export(bpy), ["hair"])


def test_negative_lights_are_named_and_zero_lights_are_not(addon, factory):
    """Finding 5: a light of negative power vanished without a word (Cycles renders it as light
    taken away). Expected: one message naming the negative lights; a 0 W light emits nothing in
    Cycles either and needs none; positive lights are exported."""
    bpy = factory
    for name, kind, energy in (("Minus", "POINT", -100.0), ("MinusArea", "AREA", -5.0),
                               ("Zero", "POINT", 0.0), ("Plus", "SPOT", 50.0)):
        light = bpy.data.lights.new(name, kind)
        light.energy = energy
        bpy.context.scene.collection.objects.link(bpy.data.objects.new(name, light))
    model = _export(bpy)
    assert len(model.lights) == 1
    negative = _left_out(model, ["negative"])
    assert negative == ["2 lights with negative power ('Minus', 'MinusArea') are not rendered: "
                        "negative lights (which take light away in Cycles) are not supported"]
    assert not _left_out(model, ["Zero"])


def test_a_volume_only_material_says_its_volume_is_not_rendered_and_lets_light_through(addon, factory):
    """Finding 5: a Volume shader on the Material Output got "no Surface shader connected;
    rendering it black". Expected: no such message; one message naming every material whose Volume
    is left out (with or without a surface); a volume-only material is transparent (Cycles renders
    the volume inside a surface that lets light through), so a fog box over the whole view leaves
    the F12 image as it was, not black."""
    bpy = factory
    scene = fast_settings(sample_scenes.build("cornell_box_1", resolution=(16, 16)))
    engine = StandInEngine()
    final_render.render_final(engine, bpy.context.evaluated_depsgraph_get())
    clear = engine.results[0].layers[0].passes["Combined"].rect[:, :3].mean()

    cam = scene.camera
    bpy.ops.mesh.primitive_cube_add(size=0.05, location=cam.location)   # the camera is inside it
    bpy.context.object.data.materials.append(_material(bpy, "Fog", surface=False))
    bpy.ops.mesh.primitive_cube_add(size=0.1, location=(100, 100, 100))
    bpy.context.object.data.materials.append(_material(bpy, "Misty Glass"))
    model = _export(bpy)
    assert not _left_out(model, ["no Surface shader"])
    assert _left_out(model, ["Volume"]) == [
        "2 material Volume shaders ('Fog', 'Misty Glass') are not rendered: volumes are not supported "
        "(a material with only a Volume shader is left transparent)"]
    fog = model.materials.names.index("Fog")
    assert model.materials.alpha[fog] == 0.0

    engine = StandInEngine()
    final_render.render_final(engine, bpy.context.evaluated_depsgraph_get())
    rgba = engine.results[0].layers[0].passes["Combined"].rect
    assert np.isfinite(rgba).all()
    assert rgba[:, :3].mean() == pytest.approx(clear, rel=0.1)
    assert len([m for _, m in engine.reports if "Volume shaders" in m]) == 1


def test_point_clouds_volume_objects_world_volume_and_displacement_are_named(addon, factory):
    """Finding 5 (the other silent drops of the exporter): point cloud and volume objects, a
    Volume shader on the World Output and a linked Displacement on the Material Output (Cycles'
    default bump). Expected: one message per kind naming them."""
    bpy = factory
    scene = bpy.context.scene
    for name, data in (("Points", bpy.data.pointclouds.new("PointsData")),
                       ("Smoke", bpy.data.volumes.new("SmokeData")),
                       ("Steam", bpy.data.volumes.new("SteamData"))):
        scene.collection.objects.link(bpy.data.objects.new(name, data))
    bpy.ops.mesh.primitive_cube_add()
    bpy.context.object.data.materials.append(_material(bpy, "Rock", volume=False, displacement=True))
    world = scene.world = bpy.data.worlds.new("Hazy")
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    out = next(n for n in world.node_tree.nodes if n.type == "OUTPUT_WORLD")
    world.node_tree.links.new(world.node_tree.nodes.new("ShaderNodeVolumeScatter").outputs[0], out.inputs["Volume"])
    model = _export(bpy)
    assert _left_out(model, ["point cloud"]) == [
        "1 point cloud object ('Points') is not rendered: point clouds are not supported"]
    assert _left_out(model, ["volume objects"]) == [
        "2 volume objects ('Smoke', 'Steam') are not rendered: volumes are not supported"]
    assert _left_out(model, ["Displacement"]) == [
        "1 material Displacement ('Rock') is not rendered: displacement and bump through the Material "
        "Output are not supported"]
    assert _left_out(model, ["World 'Hazy'"]) == [
        "World 'Hazy': its Volume shader is not rendered: volumes are not supported"]
    assert model.triangle_count == 12


def test_many_left_out_objects_give_one_message_that_counts_the_rest(addon, factory):
    """Finding 5: "once per kind": 8 hair objects (and 3 instances of each through a collection
    instance) give one message listing 5 names and counting the other 3."""
    bpy = factory
    data = bpy.data.hair_curves.new("Strands")
    group = bpy.data.collections.new("Tufts")
    for i in range(8):
        obj = _hair_curves(bpy, f"Tuft{i}", data)
        group.objects.link(obj)
    for i in range(3):
        inst = bpy.data.objects.new(f"Tufts{i}", None)
        inst.instance_type, inst.instance_collection = "COLLECTION", group
        bpy.context.scene.collection.objects.link(inst)
    hair = _left_out(_export(bpy), ["hair"])
    assert hair == ["8 hair objects ('Tuft0', 'Tuft1', 'Tuft2', 'Tuft3', 'Tuft4' and 3 more) are not "
                    "rendered: hair curves are not supported"]
