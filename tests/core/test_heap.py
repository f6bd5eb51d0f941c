"""``heap.trim``: the memory a thread freed goes back to the system (glibc's malloc_trim)."""
import sys
import threading

import numpy as np
import pytest

from ilv_engine import heap


def _rss_mib():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise AssertionError("no VmRSS")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim: Linux only")
def test_trim_returns_what_a_thread_freed_in_its_arena():
    assert heap.available()

    def work():  # 64 KiB blocks: below malloc's mmap threshold, so they stay in the thread's arena when freed
        blocks = [np.ones(8192) for _ in range(3000)]
        del blocks

    heap.trim()
    before = _rss_mib()
    t = threading.Thread(target=work)
    t.start()
    t.join()
    left = _rss_mib() - before
    assert left > 40  # (what this test is about: glibc keeps the freed blocks)
    assert heap.trim() is True
    assert _rss_mib() - before < 0.5 * left
