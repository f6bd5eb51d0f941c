"""Textures and shader node graphs at shading points (issue 18), in plain numpy + numba (no bpy).

Modules (import them by name; this package imports none of them):

* ``images``   -- :class:`~.images.ImageTexture` (an image's pixels, shared by every material that
  reads it) and ``lookup``: Cycles' image sampling (Closest / Linear / Cubic, Repeat / Extend /
  Clip / Mirror) of a batch of texture coordinates in one compiled pass.
* ``graph``    -- ``ShaderGraph`` (the core description of a Blender shader node tree) and its batched
  evaluation at n shading points.
* ``nodes``    -- the value nodes of that evaluation (Mix, Math, ColorRamp, Checker ...).
* ``color``    -- the colour arithmetic they share: colour models, sRGB, the Mix blend modes.
* ``closures`` -- the closure tree (Principled, Mix Shader ...) evaluated into per-point BSDF rows and a
  perturbed shading normal (Normal Map, Bump).
* ``shading``  -- ``Shading``: per-point BSDF rows of a ``Surface`` and the alpha test's opacity.
"""
