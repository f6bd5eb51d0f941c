"""The hemisphere gather of eq. (5): Lind and Lcaust of eq. (4) at shading points (section 3).

    Lind(x, wo) ~ 1 / (M N) sum_{j, k} f(x, wo, wi_jk) cos(theta_jk) L(x, wi_jk) / pdf(wi_jk)

over M x N stratified cells of the hemisphere (the paper's M = zenith, N = azimuth divisions), one
ray per cell, its radiance L estimated by path continuation. The M x N cells of a pixel are dealt
out to its pixel samples, so the gather's cost per pixel does not grow with the sample count.
"""
from __future__ import annotations

import numpy as np

from .. import materials as bsdf
from ..sampling import dot
from ..settings import RenderSettings
from ..surface import Surface, repeat_surface
from ..tracer import offset_origin
from .paths import continue_paths


def gather_cells(st: RenderSettings, sample_index, pixel_samples, rng):
    """Stratified (u1, u2) of the gather cells each shading point owns.

    The M x N cells of a pixel are dealt out to its pixel samples: sample s takes
    cells s, s + S, s + 2S, ... so every sample still spans the hemisphere.
    Returns (u1, u2) of shape (n, C).
    """
    M, N = st.gather_m, st.gather_n
    S = max(1, pixel_samples)
    C = max(1, (M * N) // S)
    cell = (sample_index[:, None] % S) + S * np.arange(C)[None, :]
    cell = cell % (M * N)
    j, k = np.divmod(cell, N)
    n = len(sample_index)
    u1 = (j + rng.random((n, C))) / M
    u2 = (k + rng.random((n, C))) / N
    return u1.astype(np.float32), u2.astype(np.float32)


def indirect_gather(ctx, st, s: Surface, u1, u2, rng, cancel):
    """Lind and Lcaust at the shading points ``s`` by the gather of eq. (5).

    One ray per cell (u1, u2) of :func:`gather_cells`, sampled from the BSDF (``materials.sample``:
    the weight f cos / pdf), its radiance estimated by :func:`.paths.continue_paths`; each point's
    estimate is the mean over its C cells; a point reached through mirrors or glass (``s.chain``)
    leaves its paths the bounces Cycles' limits leave it. Returns (indirect, caustic), (n, 3) float32 each (the
    ILV cache's records run their own gather, which keeps the hit distances and per-cell radiance).
    """
    n, C = u1.shape
    ind = np.zeros((n, 3), np.float32)
    caus = np.zeros((n, 3), np.float32)
    if n == 0:
        return ind, caus
    step = max(1, st.max_rays_per_batch // C)
    for a in range(0, n, step):
        b = min(n, a + step)
        rep = np.repeat(np.arange(a, b), C)
        sub = repeat_surface(s, a, b, C)
        mt, rows = sub.lobes(ctx.materials)
        wi, w, valid = bsdf.sample(mt, rows, sub.ns, sub.wo, rng.random(len(rep)),
                                   u1[a:b].ravel(), u2[a:b].ravel())
        valid &= dot(sub.ng, wi) > 0
        vi = np.nonzero(valid)[0]
        li, lc = continue_paths(ctx, st, offset_origin(sub.p[vi], sub.ng[vi], wi[vi]), wi[vi], rng, cancel,
                                chain=None if sub.chain is None else sub.chain[vi])
        wv = w[vi]
        rows = rep[vi] - a
        for c in range(3):
            ind[a:b, c] += np.bincount(rows, weights=wv[:, c] * li[:, c], minlength=b - a) / C
            caus[a:b, c] += np.bincount(rows, weights=wv[:, c] * lc[:, c], minlength=b - a) / C
    return ind, caus
