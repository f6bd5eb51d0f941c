"""What the fault suite's tests share: a scene script run in its own process, with a time bound.

A fault can hang a render, crash the process or leave a worker thread behind; run in its own
Python (the project's, with the ``bpy`` module), the test sees all three: ``rc`` is the exit code
(negative: killed by that signal), ``timed_out`` says the bound was reached (the process is
killed then). ``REGISTER`` is the prelude that registers the extension as the tests' ``addon``
fixture does; ``cli(...)`` runs ``python -m ilv_engine`` the same way.
"""
import os
import subprocess
import sys
import textwrap
import time
from dataclasses import dataclass

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

REGISTER = f"""
import importlib.util, os, sys
sys.path.insert(0, {ROOT!r})
import bpy
_spec = importlib.util.spec_from_file_location("ilv_preview_under_test", os.path.join({ROOT!r}, "__init__.py"),
                                               submodule_search_locations=[{ROOT!r}])
addon = importlib.util.module_from_spec(_spec)
sys.modules["ilv_preview_under_test"] = addon
_spec.loader.exec_module(addon)
addon.register()
import atexit
atexit.register(addon.unregister)  # bpy 4.2 crashes at exit (SIGSEGV) with the engine's classes still registered
"""


@dataclass
class Run:
    rc: int
    stdout: str
    stderr: str
    seconds: float
    timed_out: bool

    @property
    def text(self):
        return self.stdout + self.stderr

    def assert_clean(self):
        """Ended on its own with exit code 0 and no traceback in its output."""
        assert not self.timed_out, f"did not end within the bound ({self.seconds:.0f} s):\n{self.text[-3000:]}"
        assert self.rc == 0, f"exit code {self.rc}:\n{self.text[-3000:]}"
        assert "Traceback" not in self.text, self.text[-3000:]


def run_python(args, timeout, cwd=ROOT, env=None):
    """``python ARGS...`` (this interpreter) in its own process, killed after ``timeout`` seconds."""
    t0 = time.perf_counter()
    full_env = dict(os.environ, **(env or {}))
    try:
        res = subprocess.run([sys.executable, *args], cwd=cwd, env=full_env, capture_output=True, text=True,
                             timeout=timeout)
        return Run(res.returncode, res.stdout, res.stderr, time.perf_counter() - t0, False)
    except subprocess.TimeoutExpired as exc:
        out = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        err = exc.stderr.decode() if isinstance(exc.stderr, bytes) else (exc.stderr or "")
        return Run(-9, out, err, time.perf_counter() - t0, True)


def run_script(code, timeout, register=True, **kw):
    """Run ``code`` (dedented) in a fresh Python with bpy, after ``REGISTER`` unless ``register=False``."""
    body = (REGISTER if register else f"import sys\nsys.path.insert(0, {ROOT!r})\n") + textwrap.dedent(code)
    return run_python(["-c", body], timeout, **kw)


def cli(*args, timeout=300, **kw):
    """``python -m ilv_engine ARGS...`` from the repository root."""
    return run_python(["-m", "ilv_engine", *map(str, args)], timeout, **kw)
