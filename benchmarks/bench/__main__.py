"""``python -m benchmarks.bench``: the benchmark suite (see the package docstring)."""
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from benchmarks.bench.driver import main  # noqa: E402

sys.exit(main())
