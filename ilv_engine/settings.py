"""Render settings: one plain object the core reads (the core never reads bpy properties).

``properties.py`` builds one from the Blender PropertyGroup; the command line builds
one from its flags; tests build them directly.
"""
from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field, fields, replace


@dataclass
class RenderSettings:
    # Pixel sampling: samples per pixel, drawn from the pixel filter (Cycles' Blackman-Harris 1.5 px).
    pixel_samples: int = 4
    filter_width: float = 1.5
    filter_type: str = "BLACKMAN_HARRIS"
    # The hemisphere gather of equation (5): M zenith x N azimuth cells at each shading
    # point. The cells are shared among the pixel's samples (each takes M*N / pixel_samples).
    gather_m: int = 8
    gather_n: int = 16
    # Direct light: stratified samples per light per shading point.
    light_samples: int = 4
    # Bounce limits, with Cycles' meaning and defaults.
    max_bounces: int = 12
    diffuse_bounces: int = 4
    glossy_bounces: int = 4
    transmission_bounces: int = 12
    # The caustic cache (``caustics``; issue 15): photons shot per pass from the lights at the mirrors
    # and glass, whose density estimate is Lcaust at every non-delta vertex; 0: off (then the gathers'
    # rays that reach a light through mirrors or glass carry the caustics, as before).
    caustic_photons: int = 262144
    seed: int = 0
    # The render cache's priority (viewport; issue 16): a pixel on a depth / normal / object edge of
    # the frame gets at least priority_edges (0: off); a point's priority rises by priority_change
    # times the relative change of its last new sample (its temporal variance; 0: off).
    priority_edges: float = 0.0
    priority_change: float = 0.0
    # OpenImageDenoise (``denoise.py``; issue 14): F12 denoises the Combined pass (the undenoised image
    # kept as "Noisy Image"); the viewport denoises a view that has stayed still (Blender's
    # Denoise / viewport Denoise checkboxes). It changes no sample and no cached point or record.
    denoise: bool = False
    tile_size: int = 32
    # worker threads (Blender's render threads setting inside Blender; the machine's cores here)
    threads: int = field(default_factory=lambda: max(1, os.cpu_count() or 1))
    max_rays_per_batch: int = 1 << 20

    def with_(self, **changes):
        return replace(self, **changes)

    def as_dict(self):
        return asdict(self)

    @classmethod
    def from_dict(cls, data):
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})
