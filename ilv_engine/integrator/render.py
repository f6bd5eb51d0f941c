"""Whole images: the RT of eq. (4) over tiles of the image, in worker threads (section 3).

Each tile draws its random numbers from ``(seed, tile index)``, so an image does not depend on the
number of workers or the order they finish in. Radiance that is not finite never reaches a pixel
(``context.SampleGuard``; ``stats["nonfinite_samples"]`` counts what was left out), and a pass
stays within float32's range.
"""
from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from ..settings import RenderSettings
from .camera_paths import shade_pixels
from .context import COMPONENTS, RenderContext

@dataclass
class RenderResult:
    """An image's passes (the components of eq. (4), ``context.PASSES``) and the render's figures."""

    passes: dict                 # component -> (H, W, 3) float32
    stats: dict
    diagnostics: dict = field(default_factory=dict)  # name -> (H, W) float32 (not radiance)

    @property
    def combined(self):
        with np.errstate(over="ignore"):
            total = sum(self.passes[c] for c in COMPONENTS).astype(np.float32)
        if not np.isfinite(total).all():  # passes near the largest float32: their sum overflowed
            total = _to_float32(sum(self.passes[c].astype(np.float64) for c in COMPONENTS))
        return total


def _to_float32(values):
    """float64 radiance as float32, within the largest finite float32 (a sum that overflows stays finite)."""
    big = np.finfo(np.float32).max
    return np.clip(values, -big, big).astype(np.float32)


def tiles(width, height, size):
    """The tiles (x0, y0, x1, y1) of a width x height image, row by row."""
    for y0 in range(0, height, size):
        for x0 in range(0, width, size):
            yield x0, y0, min(width, x0 + size), min(height, y0 + size)


def render_image(ctx: RenderContext, camera, st: RenderSettings, progress=None, cancel=None, indirect=None):
    """Render every pixel of ``camera`` in tiles over ``st.threads`` workers.

    ``progress(done, total)`` is called from the worker threads' side after each
    tile; ``cancel()`` returning True stops the render (raises :class:`.context.Cancelled`).
    """
    W, H = camera.width, camera.height
    passes = {c: np.zeros((H, W, 3), np.float32) for c in COMPONENTS}
    tile_list = list(tiles(W, H, st.tile_size))
    rays_before = ctx.tracer.rays_traced
    guard = getattr(ctx, "guard", None)
    dropped_before = guard.dropped if guard is not None else 0
    t0 = time.perf_counter()
    done = [0]
    lock = threading.Lock()

    def work(i):
        x0, y0, x1, y1 = tile_list[i]
        yy, xx = np.mgrid[y0:y1, x0:x1]
        rng = np.random.default_rng([st.seed, i])
        res = shade_pixels(ctx, st, camera, xx.ravel(), yy.ravel(), rng, cancel, indirect)
        for c in COMPONENTS:
            passes[c][y0:y1, x0:x1] = _to_float32(res[c]).reshape(y1 - y0, x1 - x0, 3)
        with lock:
            done[0] += 1
            if progress is not None:
                progress(done[0], len(tile_list))

    threads = max(1, st.threads)
    if threads == 1:
        for i in range(len(tile_list)):
            work(i)
    else:
        with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="ilv-tile") as pool:
            futures = [pool.submit(work, i) for i in range(len(tile_list))]
            try:
                for f in futures:
                    f.result()
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
    seconds = time.perf_counter() - t0
    stats = {"seconds": seconds, "rays": int(ctx.tracer.rays_traced - rays_before), "width": W, "height": H,
             "tiles": len(tile_list),
             "nonfinite_samples": (guard.dropped if guard is not None else 0) - dropped_before}
    return RenderResult(passes, stats)
