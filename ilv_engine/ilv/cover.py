"""Coverage: where the ILV cache makes new records (paper section 2.1.2 and figure 2).

Lookup protocol (figure 2, batched): query all shading points; the ones with fewer than
``min_records`` valid records get new records computed by the hemisphere gather of equation (5),
in rounds: each round turns a random subset of the uncovered points into records (so scan-line
order leaves no bias, section 2.1.2), inserts them and queries the rest again. ``seed`` makes
records at random pixels before an image, for the same reason.

A frame may bound that work (``RecordPolicy``, an argument of ``indirect``): a record budget,
past which the points left over get a small RT gather (``FALLBACK_GATHER``) and W = 0, so the
render cache recomputes them first (section 4.4); or deferral, where ``indirect`` makes no
records and files the uncovered points in the policy for ``create_deferred`` to cover later (the
viewport, on its records thread, while it prepares the next frame).

The functions take the ``ILVCache`` and go through its ``lookup``, ``covered`` and ``create``.
"""
from __future__ import annotations

import threading

import numpy as np

from ..integrator import Cancelled, gather_cells, indirect_gather
from ..sampling import luminance
from ..surface import concat_surfaces, subset_of

# Points left without records when a frame's record budget is spent get a small RT gather
# (zenith x azimuth cells) and W = 0, so the render cache recomputes them first.
FALLBACK_GATHER = (2, 4)


class RecordPolicy:
    """What one frame's ``indirect`` calls may do where records are missing (shared by its threads).

    ``budget``: records they may still create (None: no limit); the points left over are shaded
    with the fallback gather and W = 0. ``defer``: make none; the uncovered points are collected in
    ``deferred`` (a list of surfaces) and shaded as over the budget.
    """

    def __init__(self, budget=None, defer=False):
        self.budget = None if budget is None else int(budget)
        self.deferred = [] if defer else None
        self._lock = threading.Lock()

    def take(self, k):
        """How many of k new records the budget still allows (and takes them from it)."""
        if self.budget is None:
            return k
        with self._lock:
            allow = int(min(k, max(self.budget, 0)))
            self.budget -= allow
        return allow

    def defer(self, surface):
        with self._lock:
            self.deferred.append(surface)



def indirect(cache, s, rng, cancel=None, policy=None):
    """(Lind, Lcaust, W) at shading points ``s``, creating records where too few are valid
    (figure 2) as far as ``policy`` (a ``RecordPolicy``; None: no limit) allows."""
    policy = RecordPolicy() if policy is None else policy
    n = len(s.p)
    look = cache.lookup(s)
    todo = np.nonzero(~cache.covered(s, look))[0]
    if len(todo) and policy.deferred is not None:
        policy.defer(subset_of(s, todo))
    else:
        todo = cover(cache, s, look, todo, rng, cancel, policy.take)
    with cache.lock:
        cache.stats["lookups"] += n
        cache.stats["records_reused"] += int((look.count > 0).sum())
        cache.stats["weight_sum"] += float(look.weight.sum())
    lind, lcaus = cache.radiance(s, look)
    weight = look.weight
    if len(todo):  # over the frame's record budget, or left to later
        weight = weight.copy()
        weight[todo] = 0.0
        # points with no valid record at all (diffuse or glossy part) get the RT gather
        mat = cache.ctx.materials
        glossy = mat.spec_on[s.mat[todo]]
        tab, rows = s.lobes(mat)
        none = todo[((look.count[todo] == 0) & (luminance(tab.kd[rows[todo]]) > 0))
                    | (glossy & (look.glossy_count[todo] == 0))]
        if len(none):
            rt = cache.rt
            sub = subset_of(s, none)
            u1, u2 = gather_cells(rt.with_(gather_m=FALLBACK_GATHER[0], gather_n=FALLBACK_GATHER[1]),
                                  np.zeros(len(none), np.int64), 1, rng)
            fl, fc = indirect_gather(cache.ctx, rt, sub, u1, u2, rng, cancel)
            lind, lcaus = lind.copy(), lcaus.copy()
            lind[none], lcaus[none] = fl, fc
    return lind, lcaus, weight


def cover(cache, s, look, todo, rng, cancel, take, camera=None):
    """Figure 2's rounds: records at the uncovered points ``todo`` of ``s`` until each has enough
    valid ones (``look`` is updated), as many as ``take(k)`` allows of the k each round wants.
    Returns the points still uncovered.

    From round ``max_rounds`` on, every point left gets a record of its own each round, so after
    ``min_records`` such rounds each one is covered by its own records; a point still uncovered
    then has records that cover nothing (not finite: ``ILVCache.insert`` drops them), and the
    rounds end there: those points are returned as uncovered (W = 0, like points over a budget)."""
    rounds = 0
    last = cache.settings.max_rounds + cache.settings.criteria.min_records
    while len(todo) and rounds < last:
        if cancel is not None and cancel():
            raise Cancelled()
        rounds += 1
        if rounds >= cache.settings.max_rounds:
            pick = todo
        else:
            pick = pick_round(cache, s.p, todo, rounds - 1, rng)
        allow = take(len(pick))
        if allow == 0:
            break
        if allow < len(pick):
            pick = rng.permutation(pick)[:allow]
        cache.create(subset_of(s, np.sort(pick)), rng, cancel, camera)
        sub = subset_of(s, todo)
        new_look = cache.lookup(sub)
        look.update(todo, new_look)
        todo = todo[~cache.covered(sub, new_look)]
    return todo


def create_deferred(cache, pending, rng, camera=None, budget=None, cancel=None, stop=None, batch=None):
    """The records ``indirect`` left to later (the surfaces a deferring ``RecordPolicy`` collected):
    figure 2's rounds over all of them at once, at most ``budget`` records (None: no limit), their
    radii bounded by ``camera``'s pixels. Returns the number made.

    ``stop`` (a ``threading.Event``, optional) ends the work early: it is read before each
    ``create`` call, which makes at most ``batch`` records (None: no limit), so stopping waits
    for one batch at most. The points left over keep W = 0 from their frame: the render cache
    samples them again first, and they come back here if still uncovered.

    The points are put in a fixed order first (by position), so the records do not depend on
    which shading thread filed its points first."""
    pending = [p for p in pending if len(p.p)]
    if not pending:
        return 0
    s = concat_surfaces(pending, cache.ctx.materials)
    order = np.lexsort(np.asarray(s.p, np.float64).T[::-1])
    s = subset_of(s, order)
    look = cache.lookup(s)
    todo = np.nonzero(~cache.covered(s, look))[0]
    before = cache.stats["records_created"]
    left = [np.inf if budget is None else int(budget)]
    most = np.inf if batch is None else int(batch)

    def take(k):
        if stop is not None and stop.is_set():
            return 0
        allow = int(min(k, max(left[0], 0), most))
        left[0] -= allow
        return allow

    cover(cache, s, look, todo, rng, cancel, take, camera)
    return cache.stats["records_created"] - before


def pick_round(cache, p, todo, round_index, rng):
    """The uncovered points ``todo`` that become records in round ``round_index``.

    Early rounds: one random point per occupied cell of a world grid (cell size halving
    each round), so that records made in one batch do not pile onto each other before
    the coverage test can see them. Late rounds: a random share of what is left.
    """
    st = cache.settings
    h = st.stratify_start * st.max_radius * cache.diagonal * 0.5 ** round_index
    if h < st.min_radius * cache.diagonal:
        k = max(8, int(np.ceil(st.round_fraction * len(todo))))
        return rng.permutation(todo)[:k]
    return one_per_cell(p[todo] - cache.origin, h, rng, todo)


def one_per_cell(p, h, rng, ids):
    """``ids`` of one random point per occupied cell of size ``h`` (points p relative to the grid origin)."""
    ijk = np.floor(np.asarray(p, np.float64) / h).astype(np.int64) & ((1 << 21) - 1)
    key = (ijk[:, 0] << 42) | (ijk[:, 1] << 21) | ijk[:, 2]
    order = rng.permutation(len(ids))
    _, first = np.unique(key[order], return_index=True)
    return np.asarray(ids)[order[first]]


def seed(cache, camera, fraction, rng, cancel=None):
    """Section 2.1.2: records at a random set of pixels before the image, so no scan-line bias."""
    from ..camera import generate_rays  # noqa: PLC0415
    from ..integrator import COMPONENTS, camera_chain, pixel_differentials  # noqa: PLC0415

    n = max(1, int(fraction * camera.width * camera.height))
    px = rng.integers(0, camera.width, n)
    py = rng.integers(0, camera.height, n)
    fx, fy = px + rng.random(n), py + rng.random(n)
    o, d = generate_rays(camera, fx, fy)
    scratch = {c: np.zeros((n, 3)) for c in COMPONENTS}
    sp = camera_chain(cache.ctx, cache.rt, o, d, np.arange(n), np.zeros(n, np.int64),
                      np.ones(n, np.float32), scratch, rng, cancel,
                      differentials=pixel_differentials(camera, fx, fy, o, d))
    if len(sp.pixel):
        look = cache.lookup(sp.surface)
        need = np.nonzero(~cache.covered(sp.surface, look))[0]
        if len(need):  # spread out like a first round (see pick_round)
            need = np.sort(pick_round(cache, sp.surface.p, need, 0, rng))
            cache.create(subset_of(sp.surface, need), rng, cancel)
