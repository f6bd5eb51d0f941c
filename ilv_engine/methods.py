"""The rendering methods of the paper's table 1, for a whole image (F12, command line).

* ``rt``:  the paper's ray tracer: every pixel gathers its own indirect light (eq. 5).
* ``ilv``: the same image with the indirect component from the 5D ILV cache.

(The render cache methods ``rc`` and ``ilv`` over frames are the viewport's, later.)
"""
from __future__ import annotations

import numpy as np

from .ilv import ILVCache, ILVSettings
from .integrator import render_image
from .scene import fingerprint

METHODS = ("rt", "ilv")


# Render settings a cache's records do not depend on: the work's split, and the seed (it picks the
# noise; records made under another seed are as good an estimate). Every other render setting and
# every ILV setting can change a record, where the records go, or which records a lookup accepts,
# so a change of any of them starts a new cache: the next F12 gives what a fresh process gives.
_NOT_IN_RECORDS = ("threads", "max_rays_per_batch", "seed")


def cache_key(scene, st, ilv_settings):
    """What an ILV cache's records depend on: the scene without its camera, and the settings."""
    rt = tuple((k, v) for k, v in sorted(st.as_dict().items()) if k not in _NOT_IN_RECORDS)
    return fingerprint(scene, rt, repr(ilv_settings))


def render(ctx, camera, st, method="rt", cache=None, ilv_settings=None, progress=None, cancel=None,
           diagnostics=False):
    """Render ``camera`` with ``method``. Returns (RenderResult, cache or None).

    For ``ilv`` pass the cache of an earlier render to reuse its records: it is used
    only when its key matches this scene and these settings, else a new one is made.
    ``diagnostics`` adds ``result.diagnostics`` = {"ILV Weight": (H, W), "ILV Records": (H, W)}.
    """
    if method == "rt":
        return render_image(ctx, camera, st, progress=progress, cancel=cancel), None
    if method != "ilv":
        raise ValueError(f"unknown method {method!r} (choose from {', '.join(METHODS)})")
    ilv_settings = ilv_settings or ILVSettings()
    key = cache_key(ctx.scene, st, ilv_settings)
    if cache is None or getattr(cache, "key", None) != key:
        cache = ILVCache(ctx, st, ilv_settings)
        cache.key = key
    else:
        cache.rebind(ctx, st)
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
    if diagnostics:
        from .ilv.diagnostics import record_image, weight_image  # noqa: PLC0415

        result.diagnostics = {"ILV Weight": weight_image(cache, camera), "ILV Records": record_image(cache, camera)}
    return result, cache
