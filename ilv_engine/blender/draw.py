"""Drawing a linear float image in the viewport (the ``gpu`` module); testable on an offscreen buffer.

RGBA32F textures keep bright pixels (RGBA16F overflows to inf above 65504). The
image is drawn through the engine's display-space shader, so Blender's colour
management (view transform, exposure) applies as it does for Cycles.
"""
from __future__ import annotations

import numpy as np


class ImageTexture:
    """A float texture of the latest image, re-uploaded only when the image changes."""

    def __init__(self):
        self.texture = None
        self.size = None
        self.version = -1

    def update(self, image, version):
        """Upload ``image`` ((H, W, 3) float32, row 0 at the top) if ``version`` is new."""
        import gpu  # noqa: PLC0415

        if version == self.version and self.texture is not None:
            return self.texture
        h, w = image.shape[:2]
        rgba = np.ones((h, w, 4), np.float32)
        rgba[..., :3] = np.nan_to_num(image, nan=0.0, posinf=0.0, neginf=0.0)
        data = np.ascontiguousarray(rgba[::-1]).ravel()  # GPU rows start at the bottom
        buf = gpu.types.Buffer("FLOAT", len(data), data)
        self.texture = gpu.types.GPUTexture((w, h), format="RGBA32F", data=buf)
        self.size, self.version = (w, h), version
        return self.texture

    def draw(self, x, y, width, height):
        from gpu_extras.presets import draw_texture_2d  # noqa: PLC0415

        if self.texture is not None:
            draw_texture_2d(self.texture, (x, y), width, height)

    def free(self):
        self.texture = None
