"""``ilv_engine.jit``: the kernels' machinery (numba present or missing, the threads the passes run on).

Each kernel is tested against its numpy oracle (``tests/core/oracles/``) beside its concept's other
tests: the render cache's in test_render_cache.py, the integrator's in test_integrator.py.
"""
import os
import subprocess
import sys
import threading

import pytest

from ilv_engine import jit
from core_util import KERNEL_RUN

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _run_python(code):
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root)


def test_status_names_numba():
    assert jit.available()  # numba is a requirement (requirements-dev.txt; bundled in the extension)
    import numba

    assert jit.status() == f"compiled kernels: numba {numba.__version__}"
    jit.require()


def test_a_missing_numba_gives_one_clear_message():
    """Where numba cannot be imported, ``status``, ``require`` and the first kernel call say why and
    what to do, in one line (the F12 render and the viewport show it instead of a traceback)."""
    code = (
        "import sys; sys.modules['numba'] = None\n"  # an import of numba now raises ImportError
        "from ilv_engine import jit\n"
        "from ilv_engine.render_cache.dither import error_diffusion\n"
        "import numpy as np\n"
        "print(jit.available()); print(jit.status())\n"
        "for call in (jit.require, lambda: error_diffusion(np.zeros((2, 2)))):\n"
        "    try:\n"
        "        call()\n"
        "    except jit.Unavailable as exc:\n"
        "        print(str(exc) == jit.status())\n"
    )
    out = _run_python(code).stdout.splitlines()
    assert out[0] == "False" and out[2:] == ["True", "True"]
    assert out[1].startswith("numba failed to import (ModuleNotFoundError: ")
    assert "zip built for this platform" in out[1]


@pytest.mark.parametrize("threads", [1, 3, 40])
def test_in_turns_gives_every_piece_once_in_order_per_worker(threads):
    seen = []
    lock = threading.Lock()

    def work(k, worker):
        with lock:
            seen.append((k, worker, threading.get_ident()))

    jit.in_turns(work, 17, threads)
    assert sorted(k for k, _, _ in seen) == list(range(17))
    workers = {w for _, w, _ in seen}
    assert workers <= set(range(jit.workers(17, threads)))  # (a fast worker may take them all)
    for w in workers:
        ks = [k for k, ww, _ in seen if ww == w]
        assert ks == sorted(ks)
        assert len({t for _, ww, t in seen if ww == w}) == 1  # a worker is one thread
    if threads == 1:
        assert {t for _, _, t in seen} == {threading.get_ident()}


def test_in_turns_runs_as_many_threads_as_asked_side_by_side():
    """Not a hard-coded two: ``threads`` workers run at once (each waits for all the others)."""
    n = jit.machine_threads() + 1  # this thread and the helper pool's (the machine's cores)
    barrier = threading.Barrier(n, timeout=20)
    workers = set()

    def work(k, worker):
        if k < n:
            barrier.wait()  # breaks (an error) unless n workers run at the same time
        workers.add(worker)

    jit.in_turns(work, 4 * n, n)
    assert workers == set(range(n))


def test_the_viewport_reports_a_missing_numba_in_one_line(monkeypatch, caplog):
    from ilv_engine.worker import ViewportWorker
    from test_session import cam, room
    from test_viewport_worker import wait

    monkeypatch.setitem(jit._state, "numba", None)
    monkeypatch.setitem(jit._state, "why", "ImportError: no numba here")
    made = []
    worker = ViewportWorker(lambda scene: made.append(scene))
    try:
        with caplog.at_level("ERROR", logger="ilv_preview"):
            worker.post(camera=cam(8, 8), scene=room())
            assert wait(lambda: worker.error is not None)
    finally:
        worker.stop()
    assert worker.error == jit.status() and "no numba here" in worker.error
    assert not made  # no session was made
    assert "Traceback" not in caplog.text and "zip built for this platform" in caplog.text




def _run_kernel(root, name, cache_dir):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    res = subprocess.run([sys.executable, "-c", KERNEL_RUN, root, name], env=env, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    line = next(l for l in res.stdout.splitlines() if l.startswith("RESULT"))
    _, ones, hits = line.split()
    return int(ones), int(hits)


def test_cached_kernels_load_under_every_import_name_and_follow_every_source(tmp_path):
    """numba's cache names the module a kernel was compiled under: a process that imports the
    package under another name (the add-on in Blender, a test) must not load that entry (it failed
    with "No module named ...") but keep its own; and an edit of any source of the package (a
    helper a kernel inlines lives in another file) makes the cached machine code stale."""
    import shutil

    root = tmp_path / "src"
    shutil.copytree(ROOT, root, ignore=shutil.ignore_patterns(".git", ".venv*", "__pycache__", "out", "dist", "tests",
                                                               "wheels", ".cache", "gui_harness", "benchmarks"))
    cache = tmp_path / "numba"
    first = _run_kernel(str(root), "ilv_engine", cache)
    assert first[1] == 0  # compiled
    assert _run_kernel(str(root), "ilv_engine", cache) == (first[0], 1)  # loaded from the cache
    assert _run_kernel(str(root), "addon_under_another_name", cache) == (first[0], 0)  # its own entry
    assert _run_kernel(str(root), "addon_under_another_name", cache) == (first[0], 1)
    helper = root / "ilv_engine" / "sampling.py"  # not the kernel's file
    helper.write_text(helper.read_text() + "\n# edited\n")
    assert _run_kernel(str(root), "ilv_engine", cache) == (first[0], 0)  # compiled again
