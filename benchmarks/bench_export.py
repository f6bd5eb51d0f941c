"""Export benchmark: build a ~N-triangle scene in headless Blender and time ``export_scene``.

    .venv/bin/python benchmarks/bench_export.py [--triangles N] [--instances K] [--repeat R]

With ``--instances 1`` (default) the scene is one subdivided grid of ~N triangles. With
K > 1 it is one grid of ~N/K triangles shown through K collection instances (one
evaluation, K numpy transforms). Scene building and depsgraph evaluation are not timed.
"""
import argparse
import math
import os
import sys
import time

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


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--triangles", type=int, default=1_000_000)
    ap.add_argument("--instances", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    import bpy
    from ilv_engine.blender.export import export_scene

    t0 = time.perf_counter()
    build_scene(bpy, args.triangles, max(1, args.instances))
    depsgraph = bpy.context.evaluated_depsgraph_get()
    print(f"build + evaluate: {time.perf_counter() - t0:.2f} s")
    times = []
    for _ in range(max(1, args.repeat)):
        t0 = time.perf_counter()
        model = export_scene(depsgraph)
        times.append(time.perf_counter() - t0)
    print(f"triangles: {model.triangle_count}  instances: {args.instances}  "
          f"materials: {len(model.materials)}  lights: {len(model.lights)}  messages: {model.messages}")
    print(f"export seconds: best {min(times):.3f}  mean {sum(times) / len(times):.3f}  "
          f"(runs: {', '.join(f'{t:.3f}' for t in times)})")


if __name__ == "__main__":
    main()
