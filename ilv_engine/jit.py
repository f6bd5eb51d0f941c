"""Compiled kernels (numba) for the passes numpy cannot vectorize well, and the threads they run on.

One form per pass. A per-frame pass that is a loop over every pixel or point (the render cache's
z-buffer, depth culling, hole filling, priority, error diffusion, the display filter; the ILV
cache's searches; the integrator's shading loops) is written once, as a kernel in the module that
owns its concept; a pass whose numpy form is as fast stays numpy. Numpy forms kept to check a
kernel against live with the tests (``tests/core/oracles/``), not in the product::

    from .. import jit

    @jit.kernel
    def _zbuffer_kernel(...):   # plain Python over arrays: numba compiles it
        ...

A kernel may call other kernels and ``helper``s (per-sample functions kept with their concept:
a light's sampling in ``lights``, a BSDF in ``materials``; helpers are inlined into their
callers); import them by name, not through their module.

``kernel`` compiles lazily, on first call (``cache=True``: later processes load the machine code
from the cache directory, see ``set_cache_dir``; an entry that fails to load is compiled again,
never an error), with ``nogil=True`` so that threads really run side by side, and with numpy's
error model (x / 0 is inf, not an exception).

numba is a requirement: the extension bundles its wheels for every platform the manifest claims.
Where it is missing anyway (a zip for another platform, a numba that refuses Blender's numpy),
``status()`` says so in one line and the first kernel call raises :class:`Unavailable` with that
line; ``require()`` raises it up front (the F12 render and the viewport report it to the user
instead of a traceback).

Threads: ``in_turns(work, n, threads)`` runs a pass cut into ``n`` pieces on up to ``threads``
threads (the caller passes ``RenderSettings.threads``: Blender's render threads setting, or the
machine's cores); ``in_parallel`` runs callables side by side.
"""
from __future__ import annotations

import logging
import os
import threading
import types

log = logging.getLogger("ilv_preview")
_state = {"numba": None, "why": None}
_lock = threading.Lock()


class Unavailable(RuntimeError):
    """numba cannot be imported: no kernel can run (the message says why and what to do)."""


def _load():
    if _state["numba"] is None and _state["why"] is None:
        with _lock:
            if _state["numba"] is None and _state["why"] is None:
                try:
                    import numba  # noqa: PLC0415
                    _install_locator()
                    _state["numba"] = numba
                except Exception as exc:  # ImportError, or numba refusing this numpy
                    _state["why"] = f"{type(exc).__name__}: {exc}"
    return _state["numba"]


_PACKAGE = __name__.rsplit(".", 1)[0]  # "ilv_engine", or "bl_ext.<repo>.ilv_preview.ilv_engine" in Blender


def _package_stamp():
    """(path, mtime, size) of every Python source of the core, read once a process (the Blender
    glue in ``blender/`` holds no kernel and no helper: an edit there recompiles nothing)."""
    stamp = _state.get("stamp")
    if stamp is None:
        root = os.path.dirname(os.path.abspath(__file__))
        rows = []
        for folder, dirs, files in os.walk(root):
            dirs[:] = sorted(d for d in dirs if d not in ("__pycache__", "blender"))
            for f in sorted(files):
                if f.endswith(".py"):
                    st = os.stat(os.path.join(folder, f))
                    rows.append((os.path.relpath(os.path.join(folder, f), root), st.st_mtime_ns, st.st_size))
        stamp = _state["stamp"] = tuple(rows)
    return stamp


def _install_locator():
    """Keep the cached machine code of this package's kernels apart per import name.

    numba keys its on-disk cache by source file and function, but a cached kernel names the
    module it was compiled under: one written while the code was ``ilv_engine`` (the command line)
    fails to load under ``bl_ext.<repo>.ilv_preview.ilv_engine`` (the add-on) or a test's name,
    with "No module named ...". This locator is numba's own, with the module's name added to the
    file names, so each import name keeps its own entries, and with a source stamp that covers
    every source file of the core (numba's covers the kernel's own file only, not the helpers it
    inlines from other files); other packages' functions are left to numba's locators."""
    import hashlib  # noqa: PLC0415

    from numba.core import caching  # noqa: PLC0415

    if any(getattr(c, "_ilv_package", None) == _PACKAGE for c in caching.CacheImpl._locator_classes):
        return
    defaults = list(caching.CacheImpl._locator_classes)

    class PackageLocator:
        _ilv_package = _PACKAGE

        def __init__(self, inner, module):
            self._inner = inner
            self._tag = hashlib.blake2b(module.encode(), digest_size=4).hexdigest()

        @classmethod
        def from_function(cls, py_func, py_file):
            module = getattr(py_func, "__module__", "") or ""
            if not (module == _PACKAGE or module.startswith(_PACKAGE + ".")):
                return None
            for locator_class in defaults:
                inner = locator_class.from_function(py_func, py_file)
                if inner is not None:
                    return cls(inner, module)
            return None

        def get_disambiguator(self):
            return f"{self._inner.get_disambiguator()}-{self._tag}"

        def get_source_stamp(self):
            # a kernel inlines helpers and kernels of other files: its machine code is stale when
            # any source of the package changed (a developer's edit, an extension update)
            return self._inner.get_source_stamp(), _package_stamp()

        def __getattr__(self, name):  # ensure_cache_path, get_cache_path, get_source_stamp ...
            return getattr(self._inner, name)

    caching.CacheImpl._locator_classes.insert(0, PackageLocator)


class _GuardedCache:
    """numba's on-disk cache of one kernel, whose failures cost a compilation, never the call.

    numba raises out of the kernel's first call when an entry cannot be loaded: a truncated or
    garbled file (a full disk, a killed process, a copied cache) gives ``UnpicklingError`` /
    ``EOFError``, an entry written under another import name "No module named ...", and every
    later process fails the same way until the files are deleted. Here a failed load is logged
    once and the kernel compiles; the save that follows writes a fresh index where the old one
    cannot be read, so the next process loads the good entry."""

    def __init__(self, inner, name):
        self._inner = inner
        self._name = name

    def load_overload(self, sig, target_context):
        try:
            return self._inner.load_overload(sig, target_context)
        except Exception as exc:  # noqa: BLE001  (whatever the file holds: compile instead)
            log.warning("ILV Preview: the cached machine code of %s could not be loaded (%s: %s); compiling "
                        "it again (%s)", self._name, type(exc).__name__, exc, self._inner.cache_path)
            return None

    def save_overload(self, sig, data):
        try:
            self._inner.save_overload(sig, data)
        except Exception:  # noqa: BLE001  (an unreadable index: start it again)
            try:
                self._inner.flush()
                self._inner.save_overload(sig, data)
            except Exception as exc:  # noqa: BLE001  (a read-only or full disk: the next process compiles too)
                log.warning("ILV Preview: %s could not be cached (%s: %s)", self._name, type(exc).__name__, exc)

    def __getattr__(self, name):  # cache_path, flush ... (the dispatcher's other uses)
        return getattr(self._inner, name)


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
    """Whether numba imported (the kernels can run)."""
    return _load() is not None


def status():
    """One line for the log and the user: numba's version, or why the kernels cannot run."""
    if available():
        return f"compiled kernels: numba {_state['numba'].__version__}"
    return (f"numba failed to import ({_state['why']}), so the compiled kernels cannot run: install the "
            "extension's zip built for this platform (one per platform, see the README)")


def require():
    """Raise :class:`Unavailable` (with ``status()``) unless the kernels can run."""
    if not available():
        raise Unavailable(status())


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
                raise Unavailable(status())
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
                compiled = numba.njit(cache=True, nogil=True, error_model="numpy", **opts)(fn)
                compiled._cache = _GuardedCache(compiled._cache, fn.__name__)
            except RuntimeError:  # no writable cache directory: compile in every process instead
                compiled = numba.njit(nogil=True, error_model="numpy", **opts)(fn)
            self._compiled = compiled
        return self._compiled

    def __call__(self, *args):
        return (self._compiled or self.dispatcher())(*args)


def helper(fn):
    """A kernel meant to be called from other kernels: inlined into each (per-sample functions)."""
    k = kernel(fn)
    k.inline = True
    return k


def machine_threads():
    """The machine's cores (the thread count where no setting gives one)."""
    return max(1, os.cpu_count() or 1)


def workers(n, threads):
    """How many threads ``in_turns(work, n, threads)`` runs on."""
    return max(1, min(int(n), int(threads)))


def in_parallel(*calls):
    """Run the callables side by side, the first on this thread and the rest on helper threads
    (kernels release the GIL, so each uses a core); returns their results in order."""
    if len(calls) == 1:
        return [calls[0]()]
    futures = [_helper_pool().submit(c) for c in calls[1:]]
    first = calls[0]()
    return [first] + [f.result() for f in futures]


def in_turns(work, n, threads):
    """``work(k, worker)`` for k = 0 .. n - 1 on ``workers(n, threads)`` threads: this one (worker 0)
    and helper threads (workers 1, 2 ...), each taking the next k when it is done with one, so a
    thread slowed by other work (the viewport's records thread) takes fewer; each worker's ks come
    in increasing order."""
    count = workers(n, threads)
    if count == 1:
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

    in_parallel(*[lambda t=t: run(t) for t in range(count)])


def _helper_pool():
    """One pool for every caller; its threads start as work comes (at most the machine's cores:
    ``in_turns`` asks for more only where a setting exceeds them, and those workers find the
    pieces taken)."""
    global _HELPER
    with _lock:
        if _HELPER is None:
            from concurrent.futures import ThreadPoolExecutor  # noqa: PLC0415

            _HELPER = ThreadPoolExecutor(max_workers=machine_threads(), thread_name_prefix="ilv-kernel")
        return _HELPER


_HELPER = None


def shutdown():
    """Stop the helper threads (add-on unregister); a later pass starts them again."""
    global _HELPER
    with _lock:
        pool, _HELPER = _HELPER, None
    if pool is not None:
        pool.shutdown(wait=True)
