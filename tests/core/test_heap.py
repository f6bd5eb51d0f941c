"""``heap.trim``: the memory a thread freed goes back to the system (glibc's malloc_trim)."""
import json
import os
import subprocess
import sys

import pytest

from ilv_engine import heap

# in a fresh interpreter: the test process's own arenas (16 of them after the session tests' thread
# pools, each reused by the next new thread) hold what earlier tests freed
_CHILD = r"""
import json, threading
import numpy as np
from ilv_engine import heap

def rss():
    with open("/proc/self/status") as f:
        return next(int(l.split()[1]) / 1024.0 for l in f if l.startswith("VmRSS:"))

def work():  # 64 KiB blocks: below malloc's mmap threshold, so they stay in the thread's arena when freed
    blocks = [np.ones(8192) for _ in range(3000)]
    del blocks

before = rss()
t = threading.Thread(target=work)
t.start()
t.join()
left = rss() - before
returned = heap.trim()
print(json.dumps({"left": left, "returned": returned, "after": rss() - before}))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim: Linux only")
def test_trim_returns_what_a_thread_freed_in_its_arena():
    assert heap.available()
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    out = subprocess.run([sys.executable, "-c", _CHILD], cwd=root, capture_output=True, text=True, check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["left"] > 40  # (what this test is about: glibc keeps the freed blocks)
    assert r["returned"] is True
    assert r["after"] < 0.5 * r["left"]
