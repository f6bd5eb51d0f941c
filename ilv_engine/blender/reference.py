"""Cycles renders of the same .blend: the accuracy reference, and cached copies of them."""
from __future__ import annotations

import hashlib
import json
import os
import time

from ..imageio import read_rgb

# (relative to the working directory, never inside the installed package)
CACHE = os.path.abspath(os.environ.get("ILV_REFERENCE_CACHE", os.path.join(".cache", "references")))


def render_cycles(scene, out_path, samples=1024, denoise=False, seed=0, threads=0):
    """Render ``scene`` with Cycles on the CPU into a linear 32-bit EXR. Returns stats (seconds = whole call).

    The render engine's own image, as ILV Preview's is compared: no compositing (whose File Output
    nodes would also write the user's files), no sequencer, no stamp burnt into the pixels. The
    settings of ``scene`` are changed: pass a copy of a user's scene."""
    import bpy  # noqa: PLC0415

    scene.render.use_compositing = False
    scene.render.use_sequencer = False
    scene.render.use_stamp = False

    scene.render.engine = "CYCLES"
    cy = scene.cycles
    cy.device = "CPU"
    cy.samples = int(samples)
    cy.use_adaptive_sampling = False
    cy.use_denoising = bool(denoise)
    if denoise:
        cy.denoiser = "OPENIMAGEDENOISE"
    cy.seed = int(seed)
    scene.render.threads_mode = "FIXED" if threads else "AUTO"
    if threads:
        scene.render.threads = threads
    img = scene.render.image_settings
    img.file_format = "OPEN_EXR"
    img.color_depth = "32"
    img.exr_codec = "ZIP"
    scene.render.filepath = os.path.abspath(out_path)
    scene.render.use_file_extension = False
    os.makedirs(os.path.dirname(os.path.abspath(out_path)), exist_ok=True)
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True, scene=scene.name)
    seconds = time.perf_counter() - t0
    return {"method": "cycles", "samples": int(samples), "denoise": bool(denoise), "seconds": seconds,
            "width": scene.render.resolution_x * scene.render.resolution_percentage // 100,
            "height": scene.render.resolution_y * scene.render.resolution_percentage // 100}


def reference_key(scene_spec, width, height, samples, seed=0, view=None):
    """The cache name of a reference: the scene's short name, size, samples, seed (and a view's digest)."""
    name = os.path.splitext(os.path.basename(scene_spec))[0]
    key = f"{name}_{int(width)}x{int(height)}_{int(samples)}spp_seed{int(seed)}"
    return key if view is None else f"{key}_view{view}"


def scene_digest(scene_spec):
    """A digest of the file a scene spec names (the .blend, or the builder .py of a sample scene),
    None when it names none: a reference cached for an older version of the scene is not reused."""
    from .scenes import SceneError, scene_path  # noqa: PLC0415

    try:
        with open(scene_path(scene_spec), "rb") as f:
            return hashlib.sha1(f.read()).hexdigest()[:16]
    except (SceneError, OSError):
        return None


def cached_render(key, digest, render):
    """The cached reference ``key`` (an image in CACHE), rendered by ``render(exr_path) -> stats``
    when it is missing or was rendered from another version of the scene (``digest``; a cached
    reference without one, from before digests were kept, is taken as it is). Returns
    (image (H, W, 3), stats with "cached": whether it was there)."""
    os.makedirs(CACHE, exist_ok=True)
    exr, meta = os.path.join(CACHE, key + ".exr"), os.path.join(CACHE, key + ".json")
    stats = None
    if os.path.exists(exr) and os.path.exists(meta):
        with open(meta) as f:
            stats = json.load(f)
        if digest is not None and stats.get("scene_digest", digest) != digest:
            stats = None
    cached = stats is not None
    if not cached:
        stats = dict(render(exr + ".tmp.exr"), scene_digest=digest)
        os.replace(exr + ".tmp.exr", exr)
        with open(meta, "w") as f:
            json.dump(stats, f)
    return read_rgb(exr), dict(stats, cached=cached)


def cached_reference(scene_spec, resolution, samples, load_scene, seed=0):
    """The Cycles reference image for a scene at a resolution and sample count, rendered once and kept.

    ``load_scene(spec, resolution)`` opens the scene in bpy (see ``cli.load_scene``).
    Returns (image (H, W, 3), stats; stats["cached"] says whether it was in the cache).
    """
    key = reference_key(scene_spec, resolution[0], resolution[1], samples, seed)
    return cached_render(key, scene_digest(scene_spec),
                         lambda path: render_cycles(load_scene(scene_spec, resolution), path, samples=samples,
                                                    seed=seed))
