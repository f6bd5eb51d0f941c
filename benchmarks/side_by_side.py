"""Images side by side, tone-mapped alike, with their relMSE (eps 0.01) against the last one (development only).

    .venv/bin/python benchmarks/side_by_side.py OUT.png IMAGE.exr [IMAGE.exr ...] REFERENCE.exr [--titles T ...]

Each EXR's Combined layer is shown as clip(x, 0, 1)^(1/2.2); the reference is the last image.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ilv_engine.imageio import read_rgb  # noqa: E402
from ilv_engine.metrics import relmse  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out")
    p.add_argument("images", nargs="+")
    p.add_argument("--titles", nargs="*")
    args = p.parse_args(argv)
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    imgs = [read_rgb(path) for path in args.images]
    ref = imgs[-1]
    titles = args.titles or [os.path.basename(path) for path in args.images]
    fig, axes = plt.subplots(1, len(imgs), figsize=(3.6 * len(imgs), 4.3))
    for ax, img, title in zip(np.atleast_1d(axes), imgs, titles):
        ax.imshow(np.clip(img, 0, 1) ** (1 / 2.2))
        extra = "" if img is ref else f"\nrelMSE {relmse(img, ref):.4f}, mean {img.mean() / ref.mean():.3f}"
        ax.set_title(title + extra, fontsize=8)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)


if __name__ == "__main__":
    main()
