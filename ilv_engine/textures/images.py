"""Image textures: an image's pixels, once per image, and Cycles' image sampling of them.

An :class:`ImageTexture` holds the pixels of one Blender image as the exporter read them from
``Image.pixels``: row 0 is the BOTTOM row of the image, so texture coordinate (0, 0) is the
image's bottom-left corner and (1, 1) its top-right one, as in Blender. 8-bit images stay 8-bit
(``uint8``, a quarter of the memory of floats) with a per-channel decode table ``lut`` (sRGB to
linear for the colour of an sRGB image, identity for Non-Color / linear data and for alpha); float
images are stored as float32 scene-linear values (Blender converts float buffers to scene linear
when it loads them). Non-finite float pixels become (0, 0, 0, 0), as Cycles' image loader does.

:func:`lookup` samples a batch of texture coordinates in one compiled pass, by Cycles' CPU rules
(``kernel/device/cpu/image.h``, ``ImageInterpolator``):

* pixel i covers [i, i + 1) / W, its centre is (i + 0.5) / W;
* **Closest**: the pixel floor(u W), floor(v H);
* **Linear**: bilinear between the four nearest pixel centres (x = u W - 0.5, weights 1 - t, t);
* **Cubic** (and **Smart**, which is Cubic on Cycles' CPU): the uniform cubic B-spline over the
  4 x 4 nearest pixels (Cycles' ``SET_CUBIC_SPLINE_WEIGHTS``; it smooths, it does not interpolate);
* extension **REPEAT** (periodic), **EXTEND** (the edge pixel), **MIRROR** (reflected, period 2W),
  **CLIP** (pixels outside the image read as (0, 0, 0, 0), Cycles' ``read_clip``: a Closest lookup
  outside [0, 1] is zero; Linear fades to zero over the half pixel beyond the border, Cubic over
  1.5 pixels, as in Cycles);
* 8-bit data is interpolated in its stored (encoded) values and decoded afterwards, as Cycles does
  for the byte images it keeps sRGB-encoded (``NODE_IMAGE_COMPRESS_AS_SRGB`` in ``svm_image_texture``):
  the decode reads ``lut`` at the fractional code value (linear interpolation between entries,
  within 6e-6 of the sRGB formula), so Closest gives the table's entries exactly;
* a non-finite coordinate gives (0, 0, 0, 0).

Cycles' ``frac`` maps an exact negative integer x to the pixel below it (x - 1, t = 1); the kernel
uses floor (x, t = 0): the same value for Linear and Cubic, and for Closest a difference only on
that measure-zero set of coordinates.
"""
from __future__ import annotations

import hashlib

import numpy as np

from .. import jit

CLOSEST, LINEAR, CUBIC = 0, 1, 2
REPEAT, EXTEND, CLIP, MIRROR = 0, 1, 2, 3
INTERPOLATIONS = {"Closest": CLOSEST, "Linear": LINEAR, "Cubic": CUBIC, "Smart": CUBIC}
EXTENSIONS = {"REPEAT": REPEAT, "EXTEND": EXTEND, "CLIP": CLIP, "MIRROR": MIRROR}
MISSING_RGBA = (1.0, 0.0, 1.0, 1.0)  # Cycles' colour of a missing image (TEX_IMAGE_MISSING_R, G, B, A)
_LIMIT = 2.0 ** 30  # |u W| beyond this is clamped before the integer conversion (float32 has no fraction there)


def srgb_to_linear(c):
    """The sRGB electro-optical transfer function (Cycles' ``color_srgb_to_linear``): negative -> 0."""
    c = np.asarray(c, np.float64)
    return np.where(c < 0.04045, np.maximum(c, 0.0) / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def decode_table(srgb):
    """(4, 256) float32: the linear value of each 8-bit code per channel (R, G, B, A): the sRGB
    EOTF for the colour of an sRGB image, code / 255 otherwise and for alpha."""
    codes = np.arange(256, dtype=np.float64) / 255.0
    lut = np.tile(codes, (4, 1))
    if srgb:
        lut[:3] = srgb_to_linear(codes)
    return lut.astype(np.float32)


class ImageTexture:
    """The pixels of one image, shared by every material (and the world) that reads it."""

    def __init__(self, name, data, lut=None, premultiplied=False, *, finite=False):
        """``data`` (H, W, 4) uint8 codes with their ``lut`` (identity when None) or float32 linear
        values (a pixel with a non-finite channel is zeroed on a copy unless ``finite`` says none is)."""
        data = np.ascontiguousarray(data)
        if data.ndim != 3 or data.shape[2] != 4 or data.shape[0] < 1 or data.shape[1] < 1:
            raise ValueError(f"image {name!r}: pixels must be (H, W, 4) with H, W >= 1, got {data.shape}")
        if data.dtype == np.uint8:
            lut = decode_table(False) if lut is None else np.ascontiguousarray(lut, np.float32)
            if lut.shape != (4, 256):
                raise ValueError(f"image {name!r}: the decode table must be (4, 256), got {lut.shape}")
        elif data.dtype == np.float32:
            lut = None
            if not finite and _count_nonfinite_kernel(data.reshape(-1, 4)):
                data = data.copy()
                _pad_float_kernel(data, data)
        else:
            raise ValueError(f"image {name!r}: pixels must be uint8 or float32, got {data.dtype}")
        self.name = str(name)
        self.height, self.width = int(data.shape[0]), int(data.shape[1])
        self.data = data
        self.lut = lut
        # the channels whose decode is not code / 255 (read through ``lut``); -1 for float data
        self.decode_mask = -1 if lut is None else int(sum(
            1 << c for c in range(4) if not np.array_equal(lut[c], decode_table(False)[c])))
        self.premultiplied = bool(premultiplied)  # the colour is already times alpha (the exporter says)
        self._digest = None
        self._mean = None

    @property
    def is_float(self):
        return self.data.dtype == np.float32

    @property
    def digest(self):
        """blake2b of the pixels, their shape and type, the decode table and the alpha mode (once)."""
        if self._digest is None:
            h = hashlib.blake2b(digest_size=16)
            h.update(f"{self.width}x{self.height}:{self.data.dtype.str}:{int(self.premultiplied)}".encode())
            if self.lut is not None:
                h.update(self.lut.tobytes())
            h.update(memoryview(self.data).cast("B"))
            self._digest = h.hexdigest()
        return self._digest

    @property
    def mean(self):
        """(4,) float32: the mean decoded RGBA over the pixels (a textured material's constant stand-in)."""
        if self._mean is None:
            flat = self.data.reshape(-1, 4)
            if self.lut is None:
                sums = np.zeros(4, np.float64)
                _channel_sums_kernel(flat, sums)
                self._mean = (sums / len(flat)).astype(np.float32)
            else:
                counts = np.zeros((4, 256), np.int64)
                _histogram_kernel(flat, counts)
                self._mean = ((counts * self.lut.astype(np.float64)).sum(axis=1) / len(flat)).astype(np.float32)
        return self._mean

    @property
    def nbytes(self):
        return int(self.data.nbytes)

    def __repr__(self):
        kind = "float" if self.is_float else "8-bit"
        return f"ImageTexture({self.name!r}, {self.width} x {self.height}, {kind})"

    @staticmethod
    def from_pixels(name, pixels, width, height, *, is_float, srgb, premultiplied=False):
        """The texture of Blender's ``Image.pixels`` (flat floats, bottom row first, ``channels`` per
        pixel: 4, or 1 / 2 / 3 = grey / grey + alpha / RGB, padded as Cycles does).

        8-bit images (``is_float`` False) are stored back as their codes, round(x * 255), decoded by
        the sRGB table when ``srgb``; float images as float32 (``srgb`` is ignored: Blender's float
        buffers are scene linear). One array is kept; ``pixels`` is not modified. A size that does
        not match raises ``ValueError`` with a message (the exporter falls back to ``constant``)."""
        width, height = int(width), int(height)
        px = np.asarray(pixels).reshape(-1)
        if width < 1 or height < 1:
            raise ValueError(f"image {name!r} is {width} x {height}: nothing to sample")
        count = width * height
        channels = px.size // count if px.size % count == 0 else 0
        if channels not in (1, 2, 3, 4):
            raise ValueError(f"image {name!r}: {px.size} values do not make {width} x {height} pixels of 1-4 channels")
        px = px.reshape(height, width, channels)
        if is_float:
            data = np.empty((height, width, 4), np.float32)
            _pad_float_kernel(np.ascontiguousarray(px, np.float32), data)
            return ImageTexture(name, data, None, premultiplied, finite=True)
        data = np.empty((height, width, 4), np.uint8)
        _quantize_kernel(np.ascontiguousarray(px, np.float32), data)
        return ImageTexture(name, data, decode_table(srgb), premultiplied)

    @staticmethod
    def constant(name, rgba=MISSING_RGBA):
        """A 1 x 1 float texture of one linear RGBA colour (default: Cycles' pink of a missing image)."""
        c = np.asarray(rgba, np.float32).reshape(-1)
        c = np.concatenate([c, np.ones(4 - len(c), np.float32)]) if len(c) < 4 else c[:4]
        return ImageTexture(name, c.reshape(1, 1, 4).copy())


_NO_LUT = np.zeros((4, 256), np.float32)  # the decode-table argument of float data (not read)


def lookup(tex, uv, interpolation="Linear", extension="REPEAT"):
    """(n, 4) float32 linear RGBA of ``tex`` at texture coordinates ``uv`` ((n, 2), or (n, 3) whose
    first two columns are used; (0, 0) = the bottom-left corner), sampled as Cycles does
    (module docstring). ``interpolation``: "Closest" | "Linear" | "Cubic" | "Smart"; ``extension``:
    "REPEAT" | "EXTEND" | "CLIP" | "MIRROR" (Blender's Image Texture node settings).

    Each interpolation has a kernel of its own (their block loops look alike): one kernel taking
    the mode as an argument ran 2-4x slower, its tap loops no longer unrolled."""
    mode = INTERPOLATIONS.get(interpolation)
    wrap = EXTENSIONS.get(extension)
    if mode is None:
        raise ValueError(f"unknown interpolation {interpolation!r}: choose from {', '.join(INTERPOLATIONS)}")
    if wrap is None:
        raise ValueError(f"unknown extension {extension!r}: choose from {', '.join(EXTENSIONS)}")
    uv = np.asarray(uv)
    if uv.ndim != 2 or uv.shape[1] < 2:
        raise ValueError(f"texture coordinates must be (n, 2), got {uv.shape}")
    if uv.dtype != np.float32:
        uv = uv[:, :2].astype(np.float32)
    out = np.empty((len(uv), 4), np.float32)
    if len(uv):
        _KERNELS[mode](tex.data, _NO_LUT if tex.lut is None else tex.lut, tex.decode_mask, uv, wrap, out)
    return out


_BLOCK = 32  # lookups per block: pass 1 requests the texel rows of all of them before pass 2 reads any
# (the helpers below take and return scalars: an array passed to an inlined helper per lookup costs
# reference counting there, so arrays reach helpers once per block at most)


@jit.helper
def _wrap(i, size, extension):
    """Cycles' texel index along one axis for ``extension``; -1 (a zero texel) outside for CLIP."""
    if 0 <= i < size:
        return i
    if extension == REPEAT:
        m = i % size
        return m + size if m < 0 else m
    if extension == EXTEND:
        return 0 if i < 0 else size - 1
    if extension == MIRROR:
        m = abs(i + 1 if i < 0 else i) % (2 * size)
        return 2 * size - m - 1 if m >= size else m
    return -1


@jit.helper
def _tap(i, size, extension, weight):
    """(texel index, weight) of tap i along one axis; a CLIP texel outside reads texel 0 with weight 0."""
    j = _wrap(i, size, extension)
    if j < 0:
        return 0, np.float32(0.0)
    return j, weight


@jit.helper
def _axis(c, size, interpolation):
    """(first tap, 4 weights) along one axis at coordinate c (0..1 over ``size`` pixels), in float32
    as Cycles' ``frac``: Closest the pixel floor(c size); Linear pixels i, i + 1 at x = c size - 0.5;
    Cubic pixels i - 1 .. i + 2 with Cycles' SET_CUBIC_SPLINE_WEIGHTS. x is clamped to +-2^30."""
    zero, one, half = np.float32(0.0), np.float32(1.0), np.float32(0.5)
    x = c * np.float32(size)
    if interpolation != CLOSEST:
        x = x - half
    x = min(max(x, np.float32(-_LIMIT)), np.float32(_LIMIT))
    fx = np.floor(x)
    i = np.int64(fx)
    t = x - fx
    if interpolation == CLOSEST:
        return i, one, zero, zero, zero
    if interpolation == LINEAR:
        return i, one - t, t, zero, zero
    sixth = np.float32(1.0 / 6.0)
    return (i - 1, ((-sixth * t + half) * t - half) * t + sixth, ((half * t - one) * t) * t + np.float32(2.0 / 3.0),
            ((-half * t + half) * t + half) * t + sixth, sixth * t * t * t)


@jit.helper
def _decode_block(out, ok, start, m, lut, mask):
    """8-bit data: out[start:start + m] (interpolated code values, 0..255) as linear values: the
    decode table read linearly between entries for the channels in ``mask``, else code / 255."""
    scale = np.float32(1.0 / 255.0)
    for j in range(m):
        if not ok[j]:
            continue
        n = start + j
        for c in range(4):
            code = out[n, c]
            if (mask >> c) & 1:
                code = max(code, np.float32(0.0))
                i = np.int64(code)
                if i >= 255:
                    out[n, c] = lut[c, 255]
                else:
                    out[n, c] = lut[c, i] + (code - np.float32(i)) * (lut[c, i + 1] - lut[c, i])
            else:
                out[n, c] = code * scale


@jit.kernel
def _closest_kernel(data, lut, mask, uv, extension, out):
    """Closest: out[n] = the pixel floor(u W), floor(v H); zeros where uv is not finite. ``mask``:
    -1 for float data, else the channels ``lut`` decodes (8-bit data, per block of lookups)."""
    h, w = data.shape[0], data.shape[1]
    zero = np.float32(0.0)
    ok = np.zeros(_BLOCK, np.bool_)
    total = uv.shape[0]
    for start in range(0, total, _BLOCK):
        m = min(_BLOCK, total - start)
        for j in range(m):
            n = start + j
            u, v = uv[n, 0], uv[n, 1]
            ok[j] = np.isfinite(u) and np.isfinite(v)
            if not ok[j]:
                out[n, 0] = out[n, 1] = out[n, 2] = out[n, 3] = zero
                continue
            ix = _axis(u, w, CLOSEST)[0]
            iy = _axis(v, h, CLOSEST)[0]
            x, wx = _tap(ix, w, extension, np.float32(1.0))
            y, wy = _tap(iy, h, extension, np.float32(1.0))
            s = wx * wy
            out[n, 0] = s * np.float32(data[y, x, 0])
            out[n, 1] = s * np.float32(data[y, x, 1])
            out[n, 2] = s * np.float32(data[y, x, 2])
            out[n, 3] = s * np.float32(data[y, x, 3])
        if mask >= 0:
            _decode_block(out, ok, start, m, lut, mask)


@jit.kernel
def _linear_kernel(data, lut, mask, uv, extension, out):
    """Linear: bilinear between the four nearest pixel centres, as ``_closest_kernel`` otherwise.
    Pass 1 of a block finds the taps and reads one texel of each tap row, so that the block's
    cache misses overlap; pass 2 filters."""
    h, w = data.shape[0], data.shape[1]
    zero = np.float32(0.0)
    ok = np.zeros(_BLOCK, np.bool_)
    xs = np.zeros((_BLOCK, 2), np.int64)
    ys = np.zeros((_BLOCK, 2), np.int64)
    ws = np.zeros((_BLOCK, 4), np.float32)
    touched = zero
    total = uv.shape[0]
    for start in range(0, total, _BLOCK):
        m = min(_BLOCK, total - start)
        for j in range(m):
            u, v = uv[start + j, 0], uv[start + j, 1]
            ok[j] = np.isfinite(u) and np.isfinite(v)
            if not ok[j]:
                continue
            ix, a0, a1, _, _ = _axis(u, w, LINEAR)
            iy, b0, b1, _, _ = _axis(v, h, LINEAR)
            x0, a0 = _tap(ix, w, extension, a0)
            x1, a1 = _tap(ix + 1, w, extension, a1)
            y0, b0 = _tap(iy, h, extension, b0)
            y1, b1 = _tap(iy + 1, h, extension, b1)
            xs[j, 0], xs[j, 1], ys[j, 0], ys[j, 1] = x0, x1, y0, y1
            ws[j, 0], ws[j, 1], ws[j, 2], ws[j, 3] = a0 * b0, a1 * b0, a0 * b1, a1 * b1
            touched += np.float32(data[y0, x0, 0]) + np.float32(data[y1, x0, 0])
        for j in range(m):
            n = start + j
            if not ok[j]:
                out[n, 0] = out[n, 1] = out[n, 2] = out[n, 3] = zero
                continue
            x0, x1, y0, y1 = xs[j, 0], xs[j, 1], ys[j, 0], ys[j, 1]
            w00, w10, w01, w11 = ws[j, 0], ws[j, 1], ws[j, 2], ws[j, 3]
            for c in range(4):
                out[n, c] = (w00 * np.float32(data[y0, x0, c]) + w10 * np.float32(data[y0, x1, c])
                             + w01 * np.float32(data[y1, x0, c]) + w11 * np.float32(data[y1, x1, c]))
        if mask >= 0:
            _decode_block(out, ok, start, m, lut, mask)
    return touched


@jit.kernel
def _cubic_kernel(data, lut, mask, uv, extension, out):
    """Cubic: Cycles' cubic B-spline over the 4 x 4 nearest pixels, in blocks as ``_linear_kernel``."""
    h, w = data.shape[0], data.shape[1]
    zero = np.float32(0.0)
    ok = np.zeros(_BLOCK, np.bool_)
    xs = np.zeros((_BLOCK, 4), np.int64)
    ys = np.zeros((_BLOCK, 4), np.int64)
    wx = np.zeros((_BLOCK, 4), np.float32)
    wy = np.zeros((_BLOCK, 4), np.float32)
    touched = zero
    total = uv.shape[0]
    for start in range(0, total, _BLOCK):
        m = min(_BLOCK, total - start)
        for j in range(m):
            u, v = uv[start + j, 0], uv[start + j, 1]
            ok[j] = np.isfinite(u) and np.isfinite(v)
            if not ok[j]:
                continue
            ix, a0, a1, a2, a3 = _axis(u, w, CUBIC)
            iy, b0, b1, b2, b3 = _axis(v, h, CUBIC)
            xs[j, 0], wx[j, 0] = _tap(ix, w, extension, a0)
            xs[j, 1], wx[j, 1] = _tap(ix + 1, w, extension, a1)
            xs[j, 2], wx[j, 2] = _tap(ix + 2, w, extension, a2)
            xs[j, 3], wx[j, 3] = _tap(ix + 3, w, extension, a3)
            ys[j, 0], wy[j, 0] = _tap(iy, h, extension, b0)
            ys[j, 1], wy[j, 1] = _tap(iy + 1, h, extension, b1)
            ys[j, 2], wy[j, 2] = _tap(iy + 2, h, extension, b2)
            ys[j, 3], wy[j, 3] = _tap(iy + 3, h, extension, b3)
            for q in range(4):
                touched += np.float32(data[ys[j, q], xs[j, 0], 0])
        for j in range(m):
            n = start + j
            r = g = b = a = zero
            if ok[j]:
                for qy in range(4):
                    y = ys[j, qy]
                    for qx in range(4):
                        x = xs[j, qx]
                        s = wy[j, qy] * wx[j, qx]
                        r += s * np.float32(data[y, x, 0])
                        g += s * np.float32(data[y, x, 1])
                        b += s * np.float32(data[y, x, 2])
                        a += s * np.float32(data[y, x, 3])
            out[n, 0], out[n, 1], out[n, 2], out[n, 3] = r, g, b, a
        if mask >= 0:
            _decode_block(out, ok, start, m, lut, mask)
    return touched


_KERNELS = {CLOSEST: _closest_kernel, LINEAR: _linear_kernel, CUBIC: _cubic_kernel}


@jit.kernel
def _quantize_kernel(px, data):
    """8-bit codes round(x * 255) of Blender's byte-image floats, padded to RGBA (grey, grey +
    alpha, RGB: alpha 1); non-finite values become 0."""
    h, w, c = px.shape
    for y in range(h):
        for x in range(w):
            for k in range(4):
                if c >= 3:
                    s = px[y, x, k] if k < c else np.float32(1.0)
                else:
                    s = px[y, x, 0] if k < 3 else (px[y, x, 1] if c == 2 else np.float32(1.0))
                if not np.isfinite(s):
                    s = np.float32(0.0)
                s = min(max(s, np.float32(0.0)), np.float32(1.0))
                data[y, x, k] = np.uint8(np.int64(s * np.float32(255.0) + np.float32(0.5)))


@jit.kernel
def _pad_float_kernel(px, data):
    """Float pixels padded to RGBA as ``_quantize_kernel``; a pixel with a non-finite channel
    becomes (0, 0, 0, 0) (Cycles' image loader: "make sure we don't have buggy values")."""
    h, w, c = px.shape
    for y in range(h):
        for x in range(w):
            bad = False
            for k in range(4):
                if c >= 3:
                    s = px[y, x, k] if k < c else np.float32(1.0)
                else:
                    s = px[y, x, 0] if k < 3 else (px[y, x, 1] if c == 2 else np.float32(1.0))
                bad = bad or not np.isfinite(s)
                data[y, x, k] = s
            if bad:
                data[y, x, 0] = data[y, x, 1] = data[y, x, 2] = data[y, x, 3] = np.float32(0.0)


@jit.kernel
def _count_nonfinite_kernel(flat):
    """How many values of ``flat`` are not finite."""
    bad = 0
    for i in range(flat.shape[0]):
        for c in range(flat.shape[1]):
            if not np.isfinite(flat[i, c]):
                bad += 1
    return bad


@jit.kernel
def _histogram_kernel(flat, counts):
    """counts[c, code] += 1 for every pixel of 8-bit RGBA ``flat`` (n, 4)."""
    for i in range(flat.shape[0]):
        for c in range(4):
            counts[c, flat[i, c]] += 1


@jit.kernel
def _channel_sums_kernel(flat, sums):
    """sums[c] += flat[i, c] (float64) over the float RGBA pixels ``flat`` (n, 4)."""
    for i in range(flat.shape[0]):
        for c in range(4):
            sums[c] += flat[i, c]
