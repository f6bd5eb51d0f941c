"""OpenEXR reading and writing in plain numpy + zlib (scanline files, NONE/ZIPS/ZIP codecs; reading also multi-part).

Enough for linear float images with named layers (``"DiffDir.R"`` ...): what the
command line writes and what Cycles writes with the ZIP codec. No third-party
image library is needed inside Blender or out.
"""
from __future__ import annotations

import struct
import zlib

import numpy as np

_MAGIC = 20000630
_HALF, _FLOAT = 1, 2
_NONE, _ZIPS, _ZIP = 0, 2, 3
_LINES = {_NONE: 1, _ZIPS: 1, _ZIP: 16}


def _attr(name, typ, data):
    return name.encode() + b"\0" + typ.encode() + b"\0" + struct.pack("<i", len(data)) + data


def _predict_interleave(raw):
    b = np.frombuffer(raw, np.uint8)
    half = (len(b) + 1) // 2
    t = np.empty_like(b)
    t[:half] = b[0::2]
    t[half:] = b[1::2]
    d = t.astype(np.int16)
    d[1:] = (t[1:].astype(np.int16) - t[:-1].astype(np.int16) + 128) % 256
    return d.astype(np.uint8).tobytes()


def _unpredict_deinterleave(data):
    d = np.frombuffer(data, np.uint8).astype(np.int64)
    d[1:] -= 128
    t = (np.cumsum(d) % 256).astype(np.uint8)
    half = (len(t) + 1) // 2
    out = np.empty_like(t)
    out[0::2] = t[:half]
    out[1::2] = t[half:]
    return out.tobytes()


def write_exr(path, layers, compression="ZIP"):
    """Write float32 channels. ``layers``: {name: (H, W, 3|4) array} or one (H, W, C) array.

    The layer named "" (or a bare array) becomes the R, G, B(, A) channels; other
    layers become ``name.R`` ... so Blender and other readers see render passes.
    """
    if isinstance(layers, np.ndarray):
        layers = {"": layers}
    channels = {}
    height = width = None
    for lname, img in layers.items():
        img = np.asarray(img, np.float32)
        if img.ndim == 2:
            img = img[..., None]
        h, w, c = img.shape
        height, width = (h, w) if height is None else (height, width)
        if (h, w) != (height, width):
            raise ValueError("all layers must have the same size")
        names = "RGBA"[:c] if c <= 4 else [str(i) for i in range(c)]
        for i, cn in enumerate(names):
            channels[(lname + "." if lname else "") + cn] = img[..., i]
    order = sorted(channels)
    comp = {"NONE": _NONE, "ZIPS": _ZIPS, "ZIP": _ZIP}[compression]
    chlist = b"".join(n.encode() + b"\0" + struct.pack("<iB3xii", _FLOAT, 0, 1, 1) for n in order) + b"\0"
    box = struct.pack("<iiii", 0, 0, width - 1, height - 1)
    header = (_attr("channels", "chlist", chlist) + _attr("compression", "compression", bytes([comp]))
              + _attr("dataWindow", "box2i", box) + _attr("displayWindow", "box2i", box)
              + _attr("lineOrder", "lineOrder", b"\0") + _attr("pixelAspectRatio", "float", struct.pack("<f", 1.0))
              + _attr("screenWindowCenter", "v2f", struct.pack("<ff", 0, 0))
              + _attr("screenWindowWidth", "float", struct.pack("<f", 1.0)) + b"\0")
    stack = np.stack([channels[n] for n in order], axis=1)  # (H, C, W)
    lines = _LINES[comp]
    chunks = []
    for y in range(0, height, lines):
        raw = np.ascontiguousarray(stack[y:y + lines]).astype("<f4").tobytes()
        data = raw if comp == _NONE else zlib.compress(_predict_interleave(raw), 4)
        if comp != _NONE and len(data) >= len(raw):
            data = raw  # the format allows uncompressed blocks when compression does not help
        chunks.append(struct.pack("<ii", y, len(data)) + data)
    start = 8 + len(header) + 8 * len(chunks)
    offsets, pos = [], start
    for c in chunks:
        offsets.append(pos)
        pos += len(c)
    with open(path, "wb") as f:
        f.write(struct.pack("<ii", _MAGIC, 2))
        f.write(header)
        f.write(struct.pack(f"<{len(offsets)}Q", *offsets))
        for c in chunks:
            f.write(c)


def _read_header(buf, pos):
    attrs = {}
    while buf[pos] != 0:
        end = buf.index(b"\0", pos)
        name = buf[pos:end].decode()
        tend = buf.index(b"\0", end + 1)
        size = struct.unpack_from("<i", buf, tend + 1)[0]
        attrs[name] = buf[tend + 5:tend + 5 + size]
        pos = tend + 5 + size
    return attrs, pos + 1


def _channels(attrs):
    chl, chans, p = attrs["channels"], [], 0
    while chl[p] != 0:
        end = chl.index(b"\0", p)
        chans.append((chl[p:end].decode(), struct.unpack_from("<i", chl, end + 1)[0]))
        p = end + 1 + 16
    return chans


def read_exr(path):
    """Read a scanline EXR, single- or multi-part. Returns {channel name: (H, W) float32}.

    Channels of a named part are returned as ``part.channel`` unless already so named.
    """
    with open(path, "rb") as f:
        buf = f.read()
    magic, version = struct.unpack_from("<ii", buf, 0)
    if magic != _MAGIC:
        raise ValueError(f"{path}: not an OpenEXR file")
    if version & 0x200 or version & 0x800:
        raise ValueError(f"{path}: tiled or deep EXR is not supported")
    multipart = bool(version & 0x1000)
    pos = 8
    headers = []
    while True:
        attrs, pos = _read_header(buf, pos)
        headers.append(attrs)
        if not multipart or buf[pos] == 0:
            break
    if multipart:
        pos += 1
    parts = []
    for attrs in headers:
        comp = attrs["compression"][0]
        if comp not in _LINES:
            raise ValueError(f"{path}: compression {comp} not supported (write EXRs with ZIP or no compression)")
        x0, y0, x1, y1 = struct.unpack("<iiii", attrs["dataWindow"])
        n_chunks = (y1 - y0 + 1 + _LINES[comp] - 1) // _LINES[comp]
        offsets = struct.unpack_from(f"<{n_chunks}Q", buf, pos)
        pos += 8 * n_chunks
        parts.append((attrs, comp, (x0, y0, x1, y1), offsets))
    bpp = {_HALF: 2, _FLOAT: 4}
    dt = {_HALF: "<f2", _FLOAT: "<f4"}
    out = {}
    for attrs, comp, (x0, y0, x1, y1), offsets in parts:
        chans = _channels(attrs)
        width, height = x1 - x0 + 1, y1 - y0 + 1
        part = attrs.get("name", b"").rstrip(b"\0").decode() if multipart else ""
        names = [n if not part or n.startswith(part + ".") else f"{part}.{n}" for n, _ in chans]
        planes = {n: np.zeros((height, width), np.float32) for n in names}
        lines = _LINES[comp]
        head = 12 if multipart else 8
        for off in offsets:
            y, size = struct.unpack_from("<ii", buf, off + head - 8)
            data = buf[off + head:off + head + size]
            nl = min(lines, y1 - y + 1)
            expect = nl * width * sum(bpp[t] for _, t in chans)
            if comp != _NONE and size < expect:
                data = _unpredict_deinterleave(zlib.decompress(data))
            q = 0
            for li in range(nl):
                for name, (_, t) in zip(names, chans):
                    nb = width * bpp[t]
                    planes[name][y - y0 + li] = np.frombuffer(data[q:q + nb], dt[t]).astype(np.float32)
                    q += nb
        out.update(planes)
    return out


def read_rgb(path, layer=""):
    """The (H, W, 3) colour of one layer ("" for plain R, G, B; Blender's "ViewLayer.Combined" too)."""
    ch = read_exr(path)
    for prefix in ([layer + "."] if layer else ["", "ViewLayer.Combined.", "RenderLayer.Combined.", "Combined."]):
        keys = [prefix + c for c in "RGB"]
        if all(k in ch for k in keys):
            return np.stack([ch[k] for k in keys], axis=-1)
    raise KeyError(f"{path}: no RGB channels for layer {layer!r} (has {sorted(ch)[:8]}...)")
