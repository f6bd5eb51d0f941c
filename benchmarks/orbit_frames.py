"""The viewport's displayed orbit frames at a fixed share of pixels a frame, against Cycles views: a
deterministic figure for comparing display and hole-fill changes across commits.

    .venv/bin/python benchmarks/orbit_frames.py [--scene cornell_box_1] [--resolution 256]
        [--fractions 0.02 0.08] [--reference-samples 256] [--reference-every 8] [--seeds 0 1 2]

The session is the viewport's (progressive, its records a frame) but with no frame budget and one
thread, so each frame samples the same pixels whatever the machine's load (``fraction`` of them,
the first picture too) and the records are made in order: two runs of one commit give the same
figures. Per fraction and seed (the session's random numbers; the figures are the seeds' means, the
first picture apart: a few bright samples move it 2-5x from seed to seed): the mean relMSE (eps 0.01)
and HDR-FLIP over the reference frames of the
20-degree, 40-frame orbit (every ``--reference-every``-th and the last), and each frame's relMSE,
against the bench's cached Cycles view references (``bench.common.view_reference``; rendered here
when missing).
"""
import argparse
import os
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", default="cornell_box_1")
    p.add_argument("--resolution", type=int, default=256)
    p.add_argument("--fractions", type=float, nargs="+", default=(0.02, 0.08))
    p.add_argument("--reference-samples", type=int, default=256)
    p.add_argument("--reference-every", type=int, default=8)
    p.add_argument("--seeds", type=int, nargs="+", default=(0, 1, 2),
                   help="the sessions' seeds; the figures are their means (one seed's first picture varies 2-5x)")
    args = p.parse_args(argv)
    import bpy  # noqa: F401, PLC0415
    import numpy as np  # noqa: PLC0415

    from benchmarks.bench.common import errors, export, load, reference_frames, view_reference  # noqa: PLC0415
    from benchmarks.bench.viewport import _records_per_frame, warm_up  # noqa: PLC0415
    from ilv_engine.camera import orbit_cameras  # noqa: PLC0415
    from ilv_engine.ilv import ILVSettings  # noqa: PLC0415
    from ilv_engine.session import ViewportSession  # noqa: PLC0415
    from ilv_engine.settings import RenderSettings  # noqa: PLC0415

    warm_up(lambda *a: None)
    size = (args.resolution, args.resolution)
    scene = load(args.scene, size)
    model = export()
    cams = orbit_cameras(model.camera, model, 40, 20.0)
    marks = reference_frames(len(cams), args.reference_every)
    tmp = tempfile.mkdtemp()
    refs = {k: view_reference(args.scene, scene, cams[k], args.reference_samples, tmp)[0] for k in marks}
    for fraction in args.fractions:
        runs = []  # per seed: the reference frames' relMSE and HDR-FLIP
        for seed in args.seeds:
            s = ViewportSession(model, RenderSettings(threads=1), "ilv", ILVSettings(), fraction=fraction, seed=seed,
                                progressive=True, records_per_frame=_records_per_frame())
            rel, flip = [], []
            try:
                for k, cam in enumerate(cams):
                    image = s.step(cam).image
                    if k in refs:
                        e = errors(image, refs[k])
                        rel.append(e["relmse"])
                        flip.append(e["flip"] if e["flip"] is not None else float("nan"))
            finally:
                s.close()
            runs.append((rel, flip))
            print(f"  seed {seed}: frames {marks}: " + " ".join(f"{x:.4f}" for x in rel), flush=True)
        rel = np.array([r for r, _ in runs])
        flip = np.array([f for _, f in runs])
        print(f"{args.scene} {args.resolution}x{args.resolution}, {fraction:g} of the pixels a frame, {len(runs)} "
              f"seed(s): mean relMSE {rel.mean():.4f} (first picture {rel[:, 0].mean():.4f}, the later frames "
              f"{rel[:, 1:].mean():.4f}), HDR-FLIP {np.nanmean(flip):.3f}", flush=True)

if __name__ == "__main__":
    main()
