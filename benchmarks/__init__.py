"""Development benchmarks of ILV Preview (not part of the extension zip).

``benchmarks.bench`` is the whole suite (``python -m benchmarks.bench``); the other modules are
single-figure scripts (``.venv/bin/python benchmarks/<name>.py``), each runnable on its own.
"""
