"""The rendering methods of the paper's table 1, for a whole image (F12, command line).

* ``rt``:  the paper's ray tracer: every pixel gathers its own indirect light (eq. 5).
* ``ilv``: the same image with the indirect component from the 5D ILV cache.

(The render cache methods ``rc`` and ``ilv`` over frames are the viewport's, later.)
"""
from __future__ import annotations

import numpy as np

from .ilv import ILVCache, ILVSettings
from .integrator import render_image

METHODS = ("rt", "ilv")


def render(ctx, camera, st, method="rt", cache=None, ilv_settings=None, progress=None, cancel=None,
           diagnostics=False):
    """Render ``camera`` with ``method``. Returns (RenderResult, cache or None).

    For ``ilv`` pass the cache of an earlier render to reuse its records: it is used
    only when its key (``ILVCache.key_for``) matches this scene and these settings, else a new
    one is made.
    ``diagnostics`` adds ``result.diagnostics`` = {"ILV Weight": (H, W), "ILV Records": (H, W)}.
    """
    caustics = ctx.caustics_for(st)  # the caustic cache first (``caustics``): every pixel's paths read it
    if method == "rt":
        result = render_image(ctx, camera, st, progress=progress, cancel=cancel)
        if caustics is not None:
            result.stats.update(caustics.summary())
        return result, None
    if method != "ilv":
        raise ValueError(f"unknown method {method!r} (choose from {', '.join(METHODS)})")
    ilv_settings = ilv_settings or ILVSettings()
    cache = ILVCache.reuse_or_new(cache, ctx, st, ilv_settings)
    cache.frame += 1
    before = dict(cache.stats)
    cache.set_camera(camera)
    rng = np.random.default_rng([st.seed, 7, cache.frame])
    cache.seed(camera, ilv_settings.seed_fraction, rng, cancel)
    result = render_image(ctx, camera, st, progress=progress, cancel=cancel, indirect=cache.indirect)
    after = cache.stats
    lookups = after["lookups"] - before["lookups"]
    result.stats.update({
        "records_created": after["records_created"] - before["records_created"],
        "records_reused": after["records_reused"] - before["records_reused"],
        "records": len(cache),
        "mean_weight": (after["weight_sum"] - before["weight_sum"]) / max(lookups, 1),
        "bytes_per_record": cache.summary()["bytes_per_record"],
        "gather_rays": after["gather_rays"] - before["gather_rays"],
    })
    if caustics is not None:
        result.stats.update(caustics.summary())
    if diagnostics:
        from .ilv.diagnostics import record_image, weight_image  # noqa: PLC0415

        result.diagnostics = {"ILV Weight": weight_image(cache, camera), "ILV Records": record_image(cache, camera)}
    return result, cache
