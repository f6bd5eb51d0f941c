"""The benchmark suite: every figure of the project in one JSON, with charts and a summary table.

    .venv/bin/python -m benchmarks.bench [--scenes SCENE ...] [--quick] [--out out/bench]
                                         [--parts f12 orbit table1 scaling faults stability viewport]
                                         [--f12-resolution N] [--orbit-resolution N] [--reference-samples N]
                                         [--budget-ms MS ...] [--still-s S] [--viewport-resolution W H]
                                         [--reference-every K]

(run from the repository root). A SCENE is a sample-scene name (``stress_*`` included), a ``.blend`` or a builder
``.py``, as ``python -m ilv_engine render`` takes it, for every part (the outputs are named by its stem; the
scaling part's resolution axis and the faults part's viewport runs take the first). Parts (all but ``faults``,
``stability`` and ``viewport`` run by default; one measurement after the other), one module each:

* ``f12``:    per scene, error against wall time of a whole image: the RT at a ladder of
  hemisphere resolutions (gather M x N), the ILV at a ladder of accuracy settings, Cycles (CPU)
  at 1..1024 samples with and without OpenImageDenoise, all against one cached Cycles reference.
  relMSE (eps 0.01) and HDR-FLIP.
* ``orbit``:  per scene, an orbit through the viewport session (``ViewportSession`` and
  ``orbit_cameras``, as ``python -m ilv_engine orbit`` runs it) for rt, rc and ilv, beside
  Cycles restarting at 1 sample on every frame (with and without OpenImageDenoise): per-frame
  milliseconds for every frame, per-frame error at every k-th frame (and the last one) against a
  cached Cycles reference of that frame's view.
* ``table1``: the paper's Table 1 from the orbit: first picture and next ones (median) for RT,
  RT + RC and RC + 5D ILV, with this machine's ratios beside the paper's, and the error of each.
* ``scaling``: frame time against resolution (Cornell Box 1), against triangles (sphere flake
  levels), against ILV records (the ``benchmarks/bench_query.py`` lookup), the ns per image-texture
  lookup (Closest / Linear / Cubic on a 2K 8-bit and a 2K float image), each with the peak
  resident memory of the measurement (VmHWM after resetting it through /proc/self/clear_refs; else
  the process-wide ru_maxrss, which never falls: the JSON says which).
* ``faults``: only with ``--parts faults``: issue 19's long runs, a fresh process each: F12 of a
  5M-triangle sphereflake (time, peak memory, memory held after it and after a file load), 1,000
  random viewport views and a resize storm through the viewport session (frame times, frames not
  finite, exceptions, peak memory, growth).
* ``stability``: only with ``--parts stability``: issue 16's stress cases (``sample_scenes/stress``;
  ``--scenes`` also takes a .blend or a builder .py there): per case the F12 of rt, ilv, rt and Cycles
  (+ OIDN) at the ilv's time (relMSE, HDR-FLIP, worst 1 %, blotch share), the case's orbit for rt, rc,
  ilv and Cycles 1 spp with a reference of every view (error, temporal flicker against the reference
  orbit's), and each mitigation toggled against the defaults (``stability.MITIGATIONS``).

* ``viewport``: only with ``--parts viewport``: issue 14's equal-time benchmark: orbits (20 degrees in 40
  frames) through the viewport session at frame budgets of 33 / 100 / 250 ms, 512 x 512 and 1280 x 800,
  beside Cycles at the same budget as its viewport does it (the resolution divider whose 1-sample render
  fits, upscaled, +- OIDN); per-frame relMSE and HDR-FLIP against Cycles 1024 spp of each view; after the
  camera stops, error against wall time (refinement, then OIDN) against Cycles' progressive render (+ OIDN):
  the time to relMSE 0.01 and 0.003; the session's memory at 1280 x 800. ``--quick``: Cornell Box 1 at
  256 x 256, 100 ms, 12 frames, 64 spp references, 3 s still (the CI smoke test).

The other modules: ``common`` (scene loading, Cycles renders and references, errors, memory),
``profiles`` (what each mode runs), ``charts``, ``summary`` (the markdown table), ``driver``
(arguments, the run, the output files).

Writes DIR/bench.json (every figure and the settings used), DIR/summary.md (the markdown summary,
also printed and stored in the JSON as ``summary_markdown``) and charts DIR/*.png and DIR/*.svg
(matplotlib, a development dependency imported only here, only when the charts are drawn).

``--quick`` shrinks every part to finish in a few minutes on a 2-core machine (small images, a
smaller Cycles reference, few points per curve); the JSON's ``settings`` say exactly what ran.
The hidden ``--tiny`` (or ILV_BENCH_TINY=1) shrinks it further for the test suite.
"""
from .driver import main, run

__all__ = ["main", "run"]
