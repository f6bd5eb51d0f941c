"""Compiled kernels: numba, when it can be imported, for the loops numpy cannot vectorize well.

The engine is numpy first. A few per-frame passes (the render cache's z-buffer and depth
culling, hole filling, error diffusion) are loops over every pixel or point whose numpy
form needs many full-image temporaries, and numpy's gathers hold the GIL, so the second
core sits idle. Those passes also have a compiled form, written next to their numpy form
in the module that owns the concept, and chosen at call time:

    from .. import jit

    @jit.kernel
    def _zbuffer_kernel(...):   # plain Python over arrays: numba compiles it
        ...

    if jit.enabled():
        _zbuffer_kernel(...)
    else:
        ...numpy...

A kernel may call other kernels and ``helper``s (per-sample functions kept with their concept:
a light's sampling in ``lights``, a BSDF in ``materials``; helpers are inlined into their
callers); import them by name, not through their module.

``kernel`` compiles lazily, on first call (``cache=True``: later processes load the
machine code from ``__pycache__``), with ``nogil=True`` so the viewport's two shading
threads really run side by side, and with numpy's error model (x / 0 is inf, not an
exception). Both forms compute the same thing; the tests run both.

``ILV_NO_JIT=1`` in the environment, or ``use(False)``, selects the numpy forms. Where
numba is missing or fails to import (a platform the extension bundles no wheel for), the
numpy forms run and ``status()`` says why.
"""
from __future__ import annotations

import contextlib
import os
import threading
import types

_state = {"numba": None, "why": None, "forced": None}
_lock = threading.Lock()


def _load():
    if _state["numba"] is None and _state["why"] is None:
        with _lock:
            if _state["numba"] is None and _state["why"] is None:
                if os.environ.get("ILV_NO_JIT", "").strip() not in ("", "0"):
                    _state["why"] = "disabled by ILV_NO_JIT"
                else:
                    try:
                        import numba  # noqa: PLC0415
                        _state["numba"] = numba
                    except Exception as exc:  # ImportError, or numba refusing this numpy
                        _state["why"] = f"numba unavailable ({type(exc).__name__}: {exc})"
    return _state["numba"]


def set_cache_dir(path):
    """Where numba keeps compiled kernels between processes (the extension's user directory, not
    the installed extension, which may be read-only). Takes effect for kernels not built yet."""
    if not path:
        return
    os.environ["NUMBA_CACHE_DIR"] = path
    import sys  # noqa: PLC0415

    config = sys.modules.get("numba.core.config")
    if config is not None:  # numba is already imported: its config has read the environment
        config.CACHE_DIR = path


def available():
    """Whether numba imported (the compiled forms can run)."""
    return _load() is not None


def enabled():
    """Whether the compiled forms are used now."""
    if _state["forced"] is not None:
        return _state["forced"] and available()
    return available()


def status():
    """One line for the log: which forms run, and why."""
    if enabled():
        return f"compiled kernels: numba {_state['numba'].__version__}"
    if available():
        return "compiled kernels: off (numpy forms selected)"
    return f"compiled kernels: off, {_state['why']}"


@contextlib.contextmanager
def use(flag):
    """Select the compiled (True) or numpy (False) forms inside the block (tests, benchmarks)."""
    old = _state["forced"]
    _state["forced"] = bool(flag)
    try:
        yield
    finally:
        _state["forced"] = old


class kernel:  # noqa: N801  (used as a decorator)
    """A function numba compiles on its first call (nopython, nogil, cached, numpy error model)."""

    def __init__(self, fn):
        self.fn = fn
        self.__name__ = fn.__name__
        self.__doc__ = fn.__doc__
        self._compiled = None
        self.inline = False

    def dispatcher(self):
        """The numba dispatcher (it compiles on its first call)."""
        if self._compiled is None:
            numba = _load()
            if numba is None:
                raise RuntimeError(f"{self.__name__}: {status()}")
            with _lock:
                self._build(numba)
        return self._compiled

    def _build(self, numba):
        if self._compiled is None:
            fn = self.fn
            # the kernels this one calls, bound to their own dispatchers in a copy of its globals
            calls = {k: fn.__globals__[k] for k in fn.__code__.co_names
                     if isinstance(fn.__globals__.get(k), kernel) and fn.__globals__[k] is not self}
            if calls:
                g = dict(fn.__globals__)
                g.update({k: v._build(numba) for k, v in calls.items()})
                fn = types.FunctionType(fn.__code__, g, fn.__name__, fn.__defaults__, fn.__closure__)
            opts = {"inline": "always"} if self.inline else {}
            try:
                self._compiled = numba.njit(cache=True, nogil=True, error_model="numpy", **opts)(fn)
            except RuntimeError:  # no writable cache directory: compile in every process instead
                self._compiled = numba.njit(nogil=True, error_model="numpy", **opts)(fn)
        return self._compiled

    def __call__(self, *args):
        return (self._compiled or self.dispatcher())(*args)


def helper(fn):
    """A kernel meant to be called from other kernels: inlined into each (per-sample functions)."""
    k = kernel(fn)
    k.inline = True
    return k


def in_parallel(*calls):
    """Run the callables side by side, the first on this thread and the rest on a helper thread
    (compiled kernels release the GIL, so two of them use both cores); returns their results."""
    if len(calls) == 1:
        return [calls[0]()]
    futures = [_helper_pool().submit(c) for c in calls[1:]]
    first = calls[0]()
    return [first] + [f.result() for f in futures]


def in_turns(work, n):
    """``work(k, worker)`` for k = 0 .. n - 1 on this thread (worker 0) and the helper thread
    (worker 1), each taking the next k when it is done with one, so a thread slowed by other work
    (the viewport's records thread) takes fewer; each worker's ks come in increasing order."""
    if n <= 1:
        for k in range(n):
            work(k, 0)
        return
    ks = iter(range(n))
    lock = threading.Lock()

    def run(worker):
        while True:
            with lock:
                k = next(ks, None)
            if k is None:
                return
            work(k, worker)

    in_parallel(lambda: run(0), lambda: run(1))


def _helper_pool():
    global _HELPER
    with _lock:
        if _HELPER is None:
            from concurrent.futures import ThreadPoolExecutor  # noqa: PLC0415

            _HELPER = ThreadPoolExecutor(max_workers=1, thread_name_prefix="ilv-kernel")
        return _HELPER


_HELPER = None
