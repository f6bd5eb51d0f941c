"""The paper's section 3 experiment, batched: 5D lookup cost against records and directions.

    .venv/bin/python benchmarks/bench_query.py [--records 1000 10000 100000 1000000]
        [--directions 1 10 100 1000] [--queries 100000] [--json OUT.json]

Records sit at random points of a unit cube, each computed for one of D view
directions; radii are set so that a point is inside about 8 records' spheres whatever
their number. On a glossy metal a lookup is the 5D one (position x direction); on a
diffuse material the directional half collapses and only positions are searched.
Each query is a point with a direction near one of the D directions; one batched
``ILVCache.lookup`` answers all of them (spatial candidates, icosahedron face,
criteria, weights, interpolation). The paper measured 10-15 ms per query, nearly
independent of the number of points (up to 100,000) and directions (up to 1,000).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from ilv_engine.ilv import ILVCache, ILVSettings  # noqa: E402
from ilv_engine.integrator import RenderContext, Surface  # noqa: E402
from ilv_engine.scene import SceneModel  # noqa: E402
from ilv_engine.settings import RenderSettings  # noqa: E402


def _cache(n_records, n_dirs, rng, kind="glossy"):
    scene = SceneModel()
    if kind == "glossy":  # a rough metal: view-dependent, only the 5D (position x direction) lookup
        mat = scene.materials.add("glossy", base_color=(0.8, 0.8, 0.8), metallic=1.0, roughness=0.3)
    else:  # Lambertian: the directional half collapses, only the spatial lookup
        mat = scene.materials.add("diffuse", base_color=(0.8, 0.8, 0.8), specular=0.0)
    scene.add_mesh(np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[1, 1, 1], [0, 1, 1], [1, 0, 1]]]), mat)
    ctx = RenderContext.build(scene)
    cache = ILVCache(ctx, RenderSettings(), ILVSettings())
    dirs = rng.normal(size=(n_dirs, 3))
    dirs[:, 2] = np.abs(dirs[:, 2]) + 0.2
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    radius = (6.0 / (np.pi * n_records)) ** (1 / 3)  # (4/3) pi r^3 N = 8
    which = rng.integers(0, n_dirs, n_records)
    n = n_records
    fields = {
        "position": rng.random((n, 3)).astype(np.float32),
        "normal": np.tile(np.float32([0, 0, 1]), (n, 1)),
        "sigma": dirs[which].astype(np.float32),
        "light_vector": np.tile(np.float32([0, 0, 1]), (n, 1)),
        "irradiance": np.ones((n, 3), np.float32),
        "gradient": np.zeros((n, 3, 3), np.float32),
        "caustic": np.zeros((n, 3), np.float32),
        "glossy_magnitude": np.ones((n, 3), np.float32),
        "wall": np.zeros((n, 4), np.float32),
        "d_avg": np.full(n, radius, np.float32),
        "radius": np.full(n, radius, np.float32),
        "curvature": np.zeros(n, np.float32),
        "material": np.full(n, mat, np.int32),
        "created": np.zeros(n, np.int32),
        "uses": np.zeros(n, np.int32),
    }
    t0 = time.perf_counter()
    step = 100_000  # records arrive in batches, as they do between frames
    for a in range(0, n, step):
        cache.insert({k: v[a:a + step] for k, v in fields.items()})
    return cache, dirs, time.perf_counter() - t0


def run(records=(1000, 10000, 100000, 1000000), directions=(1, 10, 100, 1000), queries=100_000, seed=0,
        kinds=("glossy", "diffuse")):
    rng = np.random.default_rng(seed)
    rows = []
    for kind, n, d in ((k, n, d) for k in kinds for n in records for d in (directions if k == "glossy" else [1])):
        cache, dirs, t_insert = _cache(n, d, rng, kind)
        pts = rng.random((queries, 3)).astype(np.float32)
        wo = dirs[rng.integers(0, d, queries)] + rng.normal(scale=0.02, size=(queries, 3))
        wo = (wo / np.linalg.norm(wo, axis=1, keepdims=True)).astype(np.float32)
        nrm = np.tile(np.float32([0, 0, 1]), (queries, 1))
        s = Surface(pts, nrm, nrm, nrm, nrm, np.zeros(queries, np.int32), wo, np.zeros(queries, np.int32))
        t0 = time.perf_counter()
        look = cache.lookup(s)
        t = time.perf_counter() - t0
        rows.append({"kind": kind, "records": n, "directions": d, "queries": queries, "seconds": t,
                     "us_per_query": 1e6 * t / queries, "insert_seconds": t_insert,
                     "mean_valid_diffuse": float(look.count.mean()),
                     "mean_valid_glossy": float(look.glossy_count.mean()),
                     "icosahedron_faces": cache.ico.face_count})
    return rows


def mathutils_kdtree_baseline(n_records=100_000, queries=20_000, seed=0):
    """The spatial half with Blender's mathutils.kdtree (one Python call per query), for comparison."""
    try:
        import bpy  # noqa: F401, PLC0415
        from mathutils.kdtree import KDTree  # noqa: PLC0415
    except ImportError:
        return None
    rng = np.random.default_rng(seed)
    pos = rng.random((n_records, 3))
    radius = (6.0 / (np.pi * n_records)) ** (1 / 3)  # (4/3) pi r^3 N = 8
    t0 = time.perf_counter()
    tree = KDTree(n_records)
    for i, p in enumerate(pos):
        tree.insert(p, i)
    tree.balance()
    t_build = time.perf_counter() - t0
    pts = rng.random((queries, 3))
    t0 = time.perf_counter()
    found = 0
    for p in pts:
        found += len(tree.find_range(p, radius))
    t = time.perf_counter() - t0
    return {"records": n_records, "queries": queries, "build_seconds": t_build,
            "us_per_query": 1e6 * t / queries, "mean_found": found / queries}


def main(argv=None):
    p = argparse.ArgumentParser(prog="benchmarks/bench_query.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--records", type=int, nargs="+", default=[1000, 10000, 100000, 1000000])
    p.add_argument("--directions", type=int, nargs="+", default=[1, 10, 100, 1000])
    p.add_argument("--queries", type=int, default=100_000)
    p.add_argument("--json")
    args = p.parse_args(argv)
    rows = run(args.records, args.directions, args.queries)
    print("| material | records | directions | us / query | valid (diffuse / glossy) | faces | insert s |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['kind']} | {r['records']} | {r['directions']} | {r['us_per_query']:.2f} | "
              f"{r['mean_valid_diffuse']:.1f} / {r['mean_valid_glossy']:.1f} | {r['icosahedron_faces']} | "
              f"{r['insert_seconds']:.2f} |")
    base = mathutils_kdtree_baseline()
    if base:
        print(f"\nmathutils.kdtree, spatial half only, {base['records']} records: {base['us_per_query']:.2f} us "
              f"per query (one Python call each, {base['mean_found']:.1f} found), build {base['build_seconds']:.2f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "mathutils_kdtree": base}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
