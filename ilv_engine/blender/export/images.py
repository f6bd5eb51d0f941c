"""bpy Image datablocks -> :class:`~ilv_engine.textures.images.ImageTexture`, once per image.

:class:`ImageCache` converts each image datablock the first time a material (or the world) reads
it and shares the result by index (``SceneModel.images``). Pixels are read with one
``Image.pixels.foreach_get`` into a float32 array (packed and file images alike; Blender loads the
buffer on first access, which changes no user-visible data). Float images are scene linear;
8-bit ones are decoded by their colour space: sRGB, or Non-Color / linear (Rec.709, CIE-XYZ).
Another colour space is treated as sRGB with a warning.

Bad input gives one message and Cycles' pink (``ImageTexture.constant("missing")``): no image,
a missing or unreadable file (no pixels, size 0 x 0). Movies and sequences use the frame Blender
has loaded, UDIM images their first tile, images over ``MAX_SIDE`` pixels on a side are
downsampled by striding; each with a warning. The user's image is never reloaded, scaled,
packed or otherwise changed.
"""
from __future__ import annotations

import math

import numpy as np

from ...textures.images import MISSING_RGBA, ImageTexture

MAX_SIDE = 8192
_LINEAR_SPACES = frozenset({"Non-Color", "Raw", "Linear", "Linear Rec.709", "scene_linear",
                            "Linear CIE-XYZ D65", "Linear CIE-XYZ E", "XYZ"})


class ImageCache:
    """The images of one export: bpy Image (original pointer) -> index into ``model.images``.

    ``kept`` (optional) is a dict that outlives the export (the viewport's): an image converted
    before is reused when its :func:`image_stamp` is the same and it is not dirty (unsaved edits,
    texture painting) or a movie / sequence, so an object edit does not read every image again.
    Its messages are reported again with it."""

    def __init__(self, model, kept=None):
        self.model = model
        self.index = {}
        self.kept = kept

    def index_of(self, image, user="Image Texture"):
        """Index of ``image`` (None: no image) in ``model.images``, converted on first use.
        ``user`` names who reads it, for the messages."""
        key = None if image is None else image.original.as_pointer()
        found = self.index.get(key)
        if found is not None:
            return found
        messages = self.model.messages
        if image is None:
            messages.append(f"{user} has no image; rendering it pink, as Cycles does")
            texture = ImageTexture.constant("missing", MISSING_RGBA)
        else:
            texture = self._convert(key, image, messages)
        self.model.images.append(texture)
        found = self.index[key] = len(self.model.images) - 1
        return found

    def _convert(self, key, image, messages):
        if self.kept is None or image.is_dirty or image.source in ("MOVIE", "SEQUENCE"):
            return image_texture(image, messages)
        stamp = image_stamp(image)
        entry = self.kept.get(key)
        if entry is None or entry[0] != stamp:
            notes = []
            entry = self.kept[key] = (stamp, image_texture(image, notes), notes)
        messages.extend(entry[2])
        return entry[1]

    def texture(self, image, user="Image Texture"):
        """The :class:`ImageTexture` of ``image`` (shared with every other reader)."""
        return self.model.images[self.index_of(image, user)]


def image_stamp(image):
    """What an image's conversion depends on besides pixels that only a reload or an edit changes
    (a reload or an edit tags the Image in the depsgraph, and the viewport then drops it)."""
    return (image.name, tuple(image.size), image.filepath, image.source, image.colorspace_settings.name,
            image.alpha_mode, image.packed_file is not None, bool(image.is_float), len(image.tiles))


def colour_space(image, messages):
    """Whether an 8-bit image's pixels are sRGB-encoded (False: Non-Color / linear data)."""
    name = image.colorspace_settings.name
    if name == "sRGB":
        return True
    if name in _LINEAR_SPACES:
        return False
    if name.startswith("Linear"):
        messages.append(f"Image '{image.name}': colour space '{name}' is read as linear Rec.709")
        return False
    messages.append(f"Image '{image.name}': colour space '{name}' is not supported; reading it as sRGB")
    return True


def image_texture(image, messages):
    """An :class:`ImageTexture` of one bpy Image; Cycles' pink with a message when it has no pixels."""
    name = image.name
    source = image.source
    try:
        width, height = (int(s) for s in image.size)
        count = len(image.pixels) if width and height else 0  # loads the buffer; no data changes
    except Exception as exc:  # an unreadable file or a broken datablock
        return _missing(name, f"cannot be read ({type(exc).__name__}: {exc})", messages)
    if count == 0 or width * height == 0:
        where = f" (file '{image.filepath}')" if source in ("FILE", "SEQUENCE", "MOVIE") else ""
        return _missing(name, f"has no pixels{where}: the file is missing or unreadable, or the image is 0 x 0",
                        messages)
    if source in ("MOVIE", "SEQUENCE"):
        messages.append(f"Image '{name}' is a {source.lower()}: using the frame Blender has loaded")
    elif source == "TILED" and len(image.tiles) > 1:
        messages.append(f"Image '{name}' has {len(image.tiles)} UDIM tiles: using its first tile only")
    channels = count // (width * height)
    if channels * width * height != count or channels not in (1, 2, 3, 4):
        return _missing(name, f"has {count} values for {width} x {height} pixels", messages)
    pixels = np.empty(count, np.float32)
    image.pixels.foreach_get(pixels)
    if max(width, height) > MAX_SIDE:
        step = math.ceil(max(width, height) / MAX_SIDE)
        grid = pixels.reshape(height, width, channels)[::step, ::step]
        height, width = grid.shape[:2]
        pixels = np.ascontiguousarray(grid).reshape(-1)
        messages.append(f"Image '{name}' is larger than {MAX_SIDE} pixels on a side: "
                        f"using every {step}th pixel ({width} x {height})")
    is_float = bool(image.is_float)
    mode = image.alpha_mode
    if mode == "NONE" and channels in (2, 4):  # Cycles ignores the alpha channel
        pixels.reshape(-1, channels)[:, -1] = 1.0
    premultiplied = mode == "PREMUL" or (is_float and mode == "STRAIGHT")  # float buffers are associated
    srgb = False if is_float else colour_space(image, messages)
    try:
        return ImageTexture.from_pixels(name, pixels, width, height, is_float=is_float, srgb=srgb,
                                        premultiplied=premultiplied)
    except ValueError as exc:
        return _missing(name, str(exc), messages)


def _missing(name, why, messages):
    messages.append(f"Image '{name}' {why}; rendering it pink, as Cycles does")
    return ImageTexture.constant("missing", MISSING_RGBA)
