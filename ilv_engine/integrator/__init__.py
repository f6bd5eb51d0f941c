"""The paper's ray tracer (RT): radiance split into the five components of equation (4).

    L(x, w) = Le + Lspec + Ldir + Lind + Lcaust

* ``context``       what every piece shares: :class:`RenderContext`, :data:`PASSES`, :class:`Cancelled`
* ``nee``           Ldir, next-event estimation with stratified samples on every light
* ``paths``         path continuation: the radiance a gather ray brings back, Lind and Lcaust
* ``gather``        the hemisphere gather of equation (5): M x N stratified cells, one ray each
* ``camera_paths``  Lspec, the camera chain through delta events, and the shading of pixels
* ``render``        whole images in tiles

Next-event estimation is the only estimator of light arriving straight from lights and emissive
triangles at non-delta vertices; rays after delta events (and camera rays) see emitters directly.
The background is not sampled and is gathered by rays that escape. :class:`Surface` and its helpers
live in ``ilv_engine.surface`` (shared with the caches and sessions) and are re-exported here.
"""
from ..surface import Surface, concat_surfaces, subset_of, surface_at
from .camera_paths import ShadingPoints, camera_chain, pixel_differentials, shade_pixels
from .context import COMPONENTS, PASSES, Cancelled, RenderContext
from .gather import gather_cells, indirect_gather
from .nee import direct_light
from .paths import continue_paths
from .render import RenderResult, render_image, tiles

__all__ = ["COMPONENTS", "PASSES", "Cancelled", "RenderContext", "RenderResult", "ShadingPoints", "Surface",
           "camera_chain", "concat_surfaces", "continue_paths", "direct_light", "gather_cells", "indirect_gather",
           "pixel_differentials", "render_image", "shade_pixels", "subset_of", "surface_at", "tiles"]
