"""Export benchmark: build a ~N-triangle scene in headless Blender and time ``export_scene``.

    .venv/bin/python benchmarks/bench_export.py [--triangles N] [--instances K] [--repeat R]
    .venv/bin/python benchmarks/bench_export.py --textured [--images 20] [--size 2048]

With ``--instances 1`` (default) the scene is one subdivided grid of ~N triangles. With
K > 1 it is one grid of ~N/K triangles shown through K collection instances (one
evaluation, K numpy transforms). ``--textured``: K (default 20) grids of ~N/K triangles, each with
its own material whose Base Color is an Image Texture of its own packed SIZE x SIZE image
(generated pixels), read through the render-active UV map; the report adds the images' memory
(each image once) and the peak memory of one export (tracemalloc: numpy's arrays included).
Scene building and depsgraph evaluation are not timed; the median of the runs is reported.
"""
import argparse
import math
import os
import statistics
import sys
import time
import tracemalloc

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def grid_mesh(bpy, name, triangles):
    """A square grid mesh with about ``triangles`` triangles, built with foreach_set."""
    n = max(1, int(math.sqrt(triangles / 2)))  # n x n quads
    xs = np.linspace(-1.0, 1.0, n + 1, dtype=np.float32)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    co = np.stack([gx, gy, 0.1 * np.sin(4 * gx) * np.cos(4 * gy)], axis=-1).reshape(-1, 3)
    idx = np.arange((n + 1) * (n + 1), dtype=np.int32).reshape(n + 1, n + 1)
    quads = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], axis=-1).reshape(-1)
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(co))
    mesh.vertices.foreach_set("co", co.ravel())
    mesh.loops.add(len(quads))
    mesh.loops.foreach_set("vertex_index", quads)
    mesh.polygons.add(n * n)
    mesh.polygons.foreach_set("loop_start", np.arange(0, 4 * n * n, 4, dtype=np.int32))
    mesh.polygons.foreach_set("use_smooth", np.ones(n * n, bool))
    mesh.update()
    mesh.validate()
    return mesh


def build_scene(bpy, triangles, instances):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    mesh = grid_mesh(bpy, "BenchGrid", triangles / instances)
    mat = bpy.data.materials.new("BenchMat")
    mesh.materials.append(mat)
    obj = bpy.data.objects.new("BenchGrid", mesh)
    if instances == 1:
        scene.collection.objects.link(obj)
    else:
        coll = bpy.data.collections.new("BenchSource")
        coll.objects.link(obj)
        side = int(math.ceil(math.sqrt(instances)))
        for i in range(instances):
            inst = bpy.data.objects.new(f"Inst{i}", None)
            inst.instance_type = "COLLECTION"
            inst.instance_collection = coll
            inst.location = (2.5 * (i % side), 2.5 * (i // side), 0.0)
            inst.rotation_euler = (0.0, 0.0, 0.1 * i)
            scene.collection.objects.link(inst)
    light = bpy.data.objects.new("Light", bpy.data.lights.new("Light", "POINT"))
    light.location = (0, 0, 5)
    scene.collection.objects.link(light)
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    cam.location = (0, -6, 4)
    scene.collection.objects.link(cam)
    scene.camera = cam


def textured_scene(bpy, triangles, images, size):
    """``images`` grids of ~triangles / images triangles, each with a material textured by its
    own packed ``size`` x ``size`` image on Base Color."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    side = int(math.ceil(math.sqrt(images)))
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    for i in range(images):
        img = bpy.data.images.new(f"Tex{i}", size, size, alpha=True)
        px = np.empty((size, size, 4), np.float32)
        px[..., 0] = 0.5 + 0.5 * np.sin((i + 1) * 6.0 * x)
        px[..., 1] = 0.5 + 0.5 * np.cos((i + 2) * 5.0 * y)
        px[..., 2] = (x + y + i / images) % 1.0
        px[..., 3] = 1.0
        img.pixels.foreach_set(px.ravel())
        img.pack()
        mat = bpy.data.materials.new(f"Mat{i}")
        tree = mat.node_tree
        bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
        tex = tree.nodes.new("ShaderNodeTexImage")
        tex.image = img
        tree.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
        mesh = grid_mesh(bpy, f"Grid{i}", triangles / images)
        layer = mesh.uv_layers.new(name="UVMap")
        co = np.empty(3 * len(mesh.vertices), np.float32)
        mesh.vertices.foreach_get("co", co)
        corner_vert = np.empty(len(mesh.loops), np.int32)
        mesh.loops.foreach_get("vertex_index", corner_vert)
        uv = (co.reshape(-1, 3)[corner_vert, :2] + 1.0) / 2.0
        layer.uv.foreach_set("vector", uv.ravel())
        mesh.materials.append(mat)
        obj = bpy.data.objects.new(f"Grid{i}", mesh)
        obj.location = (2.5 * (i % side), 2.5 * (i // side), 0.0)
        scene.collection.objects.link(obj)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--triangles", type=int, default=1_000_000)
    ap.add_argument("--instances", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--textured", action="store_true", help="20 materials with a 2K image each")
    ap.add_argument("--images", type=int, default=20)
    ap.add_argument("--size", type=int, default=2048)
    args = ap.parse_args()

    import bpy
    from ilv_engine.blender.export import export_scene

    t0 = time.perf_counter()
    if args.textured:
        textured_scene(bpy, args.triangles, max(1, args.images), args.size)
    else:
        build_scene(bpy, args.triangles, max(1, args.instances))
    depsgraph = bpy.context.evaluated_depsgraph_get()
    print(f"build + evaluate: {time.perf_counter() - t0:.2f} s")
    times = []
    for _ in range(max(1, args.repeat)):
        t0 = time.perf_counter()
        model = export_scene(depsgraph)
        times.append(time.perf_counter() - t0)
    if args.textured:  # the viewport's re-export after an object edit: converted images are kept
        kept = {}
        export_scene(depsgraph, kept_images=kept)
        again = []
        for _ in range(max(1, args.repeat)):
            t0 = time.perf_counter()
            export_scene(depsgraph, kept_images=kept)
            again.append(time.perf_counter() - t0)
        print(f"re-export with the images kept (the viewport's): median {statistics.median(again):.3f} s")
    tracemalloc.start()
    model = export_scene(depsgraph)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    print(f"triangles: {model.triangle_count}  instances: {args.instances}  "
          f"materials: {len(model.materials)}  graphs: {len(model.material_graphs)}  "
          f"images: {len(model.images)}  lights: {len(model.lights)}  messages: {model.messages}")
    image_mb = sum(t.nbytes for t in model.images) / 2 ** 20
    attr_mb = sum(a.nbytes for a in model.attributes.values()) / 2 ** 20
    print(f"export seconds: median {statistics.median(times):.3f}  best {min(times):.3f}  "
          f"(runs: {', '.join(f'{t:.3f}' for t in times)})")
    print(f"memory: images {image_mb:.1f} MiB (each once), attributes {attr_mb:.1f} MiB, "
          f"peak during one export {peak / 2 ** 20:.1f} MiB (tracemalloc)")


if __name__ == "__main__":
    main()
