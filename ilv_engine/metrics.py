"""Error metrics against a reference image (linear radiance, (H, W, 3))."""
from __future__ import annotations

import numpy as np

RELMSE_EPS = 0.01


def relmse(image, reference, eps=RELMSE_EPS):
    """Mean over pixels and channels of (x - ref)^2 / (ref^2 + eps)."""
    x = np.asarray(image, np.float64)[..., :3]
    r = np.asarray(reference, np.float64)[..., :3]
    return float(np.mean((x - r) ** 2 / (r * r + eps)))


def mean_radiance(image):
    return float(np.mean(np.asarray(image, np.float64)[..., :3]))


def hdr_flip(image, reference):
    """Mean HDR-FLIP (development tool only: needs the ``flip-evaluator`` package)."""
    import flip_evaluator  # noqa: PLC0415  (dev dependency, not bundled in the extension)

    ref = np.ascontiguousarray(np.clip(np.nan_to_num(reference[..., :3]), 0, None), np.float32)
    test = np.ascontiguousarray(np.clip(np.nan_to_num(image[..., :3]), 0, None), np.float32)
    _, mean, _ = flip_evaluator.evaluate(ref, test, "HDR", inputsRGB=False, applyMagma=False, computeMeanError=True)
    return float(mean)
