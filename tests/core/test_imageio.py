"""OpenEXR round trips, files written by hand to the spec, and the error metrics."""
import struct
import zlib

import numpy as np
import pytest

from ilv_engine.imageio import read_exr, read_rgb, write_exr
from ilv_engine.metrics import mean_radiance, relmse


def layers(rng, h, w):
    return {"": rng.normal(size=(h, w, 3)).astype(np.float32),
            "Diffuse Direct": rng.random((h, w, 3)).astype(np.float32),
            "Alpha4": rng.normal(size=(h, w, 4)).astype(np.float32) * 1e3,
            "Flat": np.full((h, w, 3), 0.25, np.float32)}


def expected_channels(lay):
    out = {}
    for name, img in lay.items():
        for i, c in enumerate("RGBA"[:img.shape[2]]):
            out[(name + "." if name else "") + c] = img[..., i]
    return out


@pytest.mark.parametrize("compression", ["NONE", "ZIPS", "ZIP"])
@pytest.mark.parametrize("h,w", [(1, 1), (5, 7), (17, 3), (33, 16)])
def test_round_trip(tmp_path, compression, h, w):
    rng = np.random.default_rng(h * 100 + w)
    lay = layers(rng, h, w)
    path = tmp_path / f"img_{compression}.exr"
    write_exr(str(path), lay, compression=compression)
    ch = read_exr(str(path))
    exp = expected_channels(lay)
    assert set(ch) == set(exp)
    for k, v in exp.items():
        assert ch[k].shape == (h, w) and ch[k].dtype == np.float32
        np.testing.assert_array_equal(ch[k], v)
    np.testing.assert_array_equal(read_rgb(str(path)), lay[""])
    np.testing.assert_array_equal(read_rgb(str(path), "Diffuse Direct"), lay["Diffuse Direct"])
    np.testing.assert_array_equal(read_rgb(str(path), "Alpha4"), lay["Alpha4"][..., :3])


def test_zip_compresses_smooth_images(tmp_path):
    img = np.tile(np.linspace(0, 1, 64, dtype=np.float32)[None, :, None], (48, 1, 3))
    write_exr(str(tmp_path / "n.exr"), img, compression="NONE")
    write_exr(str(tmp_path / "z.exr"), img, compression="ZIP")
    assert (tmp_path / "z.exr").stat().st_size < 0.5 * (tmp_path / "n.exr").stat().st_size
    np.testing.assert_array_equal(read_rgb(str(tmp_path / "z.exr")), img)


def test_bare_array_and_2d(tmp_path):
    img = np.arange(12, dtype=np.float32).reshape(3, 4)
    write_exr(str(tmp_path / "g.exr"), img)
    ch = read_exr(str(tmp_path / "g.exr"))
    assert list(ch) == ["R"]
    np.testing.assert_array_equal(ch["R"], img)
    with pytest.raises(ValueError):
        write_exr(str(tmp_path / "bad.exr"), {"a": np.zeros((2, 2, 3)), "b": np.zeros((3, 2, 3))})


# -- an independent decoder / encoder following the OpenEXR file layout -------------------------
def parse_header(buf, pos):
    attrs = {}
    while buf[pos] != 0:
        n_end = buf.index(b"\0", pos)
        t_end = buf.index(b"\0", n_end + 1)
        size, = struct.unpack_from("<i", buf, t_end + 1)
        attrs[buf[pos:n_end].decode()] = (buf[n_end + 1:t_end].decode(), buf[t_end + 5:t_end + 5 + size])
        pos = t_end + 5 + size
    return attrs, pos + 1


def undo_zip(data):
    raw = bytearray(zlib.decompress(data))
    for i in range(1, len(raw)):  # predictor
        raw[i] = (raw[i - 1] + raw[i] - 128) & 0xFF
    half = (len(raw) + 1) // 2
    out = bytearray(len(raw))
    out[0::2] = raw[:half]
    out[1::2] = raw[half:]
    return bytes(out)


@pytest.mark.parametrize("compression,code,lines", [("NONE", 0, 1), ("ZIP", 3, 16)])
def test_written_file_follows_the_spec(tmp_path, compression, code, lines):
    h, w = 19, 5
    rng = np.random.default_rng(9)
    lay = {"": np.round(rng.random((h, w, 3)), 2).astype(np.float32),   # compressible
           "Emission": np.zeros((h, w, 3), np.float32)}
    path = tmp_path / "s.exr"
    write_exr(str(path), lay, compression=compression)
    buf = path.read_bytes()
    assert struct.unpack_from("<ii", buf, 0) == (20000630, 2)
    attrs, pos = parse_header(buf, 8)
    for name in ("channels", "compression", "dataWindow", "displayWindow", "lineOrder", "pixelAspectRatio",
                 "screenWindowCenter", "screenWindowWidth"):
        assert name in attrs
    assert attrs["compression"] == ("compression", bytes([code]))
    assert struct.unpack("<iiii", attrs["dataWindow"][1]) == (0, 0, w - 1, h - 1)
    chl = attrs["channels"][1]
    names, p = [], 0
    while chl[p] != 0:
        e = chl.index(b"\0", p)
        names.append(chl[p:e].decode())
        assert struct.unpack_from("<i", chl, e + 1)[0] == 2  # FLOAT
        p = e + 17
    assert names == sorted(names) == ["B", "Emission.B", "Emission.G", "Emission.R", "G", "R"]
    n_chunks = -(-h // lines)
    offsets = struct.unpack_from(f"<{n_chunks}Q", buf, pos)
    planes = {n: np.zeros((h, w), np.float32) for n in names}
    compressed = 0
    for i, off in enumerate(offsets):
        y, size = struct.unpack_from("<ii", buf, off)
        assert y == i * lines
        data = buf[off + 8:off + 8 + size]
        nl = min(lines, h - y)
        if code != 0 and size < nl * w * 4 * len(names):
            data = undo_zip(data)
            compressed += 1
        assert len(data) == nl * w * 4 * len(names)
        q = 0
        for li in range(nl):
            for n in names:
                planes[n][y + li] = np.frombuffer(data[q:q + 4 * w], "<f4")
                q += 4 * w
    for k, v in expected_channels(lay).items():
        np.testing.assert_array_equal(planes[k], v)
    assert compressed == (n_chunks if code else 0)


def attr(name, typ, data):
    return name.encode() + b"\0" + typ.encode() + b"\0" + struct.pack("<i", len(data)) + data


def hand_header(chans, w, h, extra=b""):
    chl = b"".join(n.encode() + b"\0" + struct.pack("<iB3xii", t, 0, 1, 1) for n, t in chans) + b"\0"
    box = struct.pack("<iiii", 0, 0, w - 1, h - 1)
    return (attr("channels", "chlist", chl) + attr("compression", "compression", b"\0")
            + attr("dataWindow", "box2i", box) + attr("displayWindow", "box2i", box)
            + attr("lineOrder", "lineOrder", b"\0") + attr("pixelAspectRatio", "float", struct.pack("<f", 1))
            + attr("screenWindowCenter", "v2f", struct.pack("<ff", 0, 0))
            + attr("screenWindowWidth", "float", struct.pack("<f", 1)) + extra + b"\0")


def scanlines(planes, chans, w, h):
    out = []
    for y in range(h):
        row = b"".join(planes[n][y].astype("<f2" if t == 1 else "<f4").tobytes() for n, t in chans)
        out.append((y, row))
    return out


def test_read_hand_written_half_float_file(tmp_path):
    """A single-part NONE file with HALF channels (as other tools write them)."""
    w, h = 3, 2
    chans = [("B", 1), ("G", 1), ("R", 1), ("Z", 2)]
    planes = {"R": np.array([[0.5, 1, 2], [4, -1, 0.25]]), "G": np.full((h, w), 0.125),
              "B": np.array([[3, 5, 7], [9, 11, 13]]), "Z": np.array([[1.1, 2.2, 3.3], [4.4, 5.5, 6.6]])}
    header = hand_header(chans, w, h)
    lines = scanlines(planes, chans, w, h)
    start = 8 + len(header) + 8 * h
    body, offs, pos = b"", [], start
    for y, row in lines:
        chunk = struct.pack("<ii", y, len(row)) + row
        offs.append(pos)
        pos += len(chunk)
        body += chunk
    path = tmp_path / "half.exr"
    path.write_bytes(struct.pack("<ii", 20000630, 2) + header + struct.pack(f"<{h}Q", *offs) + body)
    ch = read_exr(str(path))
    np.testing.assert_array_equal(ch["R"], planes["R"].astype(np.float32))
    np.testing.assert_array_equal(ch["B"], planes["B"].astype(np.float32))
    np.testing.assert_allclose(ch["Z"], planes["Z"], rtol=1e-7)
    np.testing.assert_array_equal(read_rgb(str(path))[..., 1], 0.125)


def test_read_hand_written_multipart_file(tmp_path):
    """Two named parts (as Blender's multi-layer files can be): channels come back as part.channel."""
    w, h = 2, 3
    rng = np.random.default_rng(1)
    parts = {"ViewLayer.Combined": rng.random((h, w, 3)), "ViewLayer.Diffuse Direct": rng.random((h, w, 3))}
    chans = [("B", 2), ("G", 2), ("R", 2)]
    headers, tables = b"", []
    for name in parts:
        extra = (attr("name", "string", name.encode()) + attr("type", "string", b"scanlineimage")
                 + attr("chunkCount", "int", struct.pack("<i", h)))
        headers += hand_header(chans, w, h, extra)
    headers += b"\0"
    start = 8 + len(headers) + 8 * h * len(parts)
    body, offs, pos = b"", [], start
    for pi, (name, img) in enumerate(parts.items()):
        planes = {c: img[..., i] for i, c in enumerate("RGB")}
        for y, row in scanlines(planes, chans, w, h):
            chunk = struct.pack("<iii", pi, y, len(row)) + row
            offs.append(pos)
            pos += len(chunk)
            body += chunk
    path = tmp_path / "multi.exr"
    path.write_bytes(struct.pack("<ii", 20000630, 2 | 0x1000) + headers + struct.pack(f"<{len(offs)}Q", *offs) + body)
    ch = read_exr(str(path))
    assert set(ch) == {f"{p}.{c}" for p in parts for c in "RGB"}
    np.testing.assert_array_equal(read_rgb(str(path)), parts["ViewLayer.Combined"].astype(np.float32))
    np.testing.assert_array_equal(read_rgb(str(path), "ViewLayer.Diffuse Direct"),
                                  parts["ViewLayer.Diffuse Direct"].astype(np.float32))


def test_read_rgb_layer_lookup(tmp_path):
    rng = np.random.default_rng(2)
    comb = rng.random((2, 3, 3)).astype(np.float32)
    other = rng.random((2, 3, 3)).astype(np.float32)
    path = str(tmp_path / "blender.exr")
    write_exr(path, {"ViewLayer.Combined": comb, "ViewLayer.Emission": other})
    np.testing.assert_array_equal(read_rgb(path), comb)          # Blender's combined layer found by default
    np.testing.assert_array_equal(read_rgb(path, "ViewLayer.Emission"), other)
    with pytest.raises(KeyError):
        read_rgb(path, "ViewLayer.Missing")
    path2 = str(tmp_path / "plain.exr")
    write_exr(path2, {"": other, "Combined": comb})
    np.testing.assert_array_equal(read_rgb(path2), other)        # bare R, G, B first
    np.testing.assert_array_equal(read_rgb(path2, "Combined"), comb)


def test_not_an_exr(tmp_path):
    p = tmp_path / "x.png"
    p.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 64)
    with pytest.raises(ValueError):
        read_exr(str(p))
    with pytest.raises(ValueError):
        read_rgb(str(p))


def test_relmse_hand_example():
    img = np.array([[[1.0, 2.0, 3.0], [0.0, 0.5, 0.1]]])
    ref = np.array([[[1.0, 1.0, 1.0], [0.0, 0.0, 0.1]]])
    # per value (x - r)^2 / (r^2 + 0.01): 0, 1/1.01, 4/1.01, 0, 0.25/0.01, 0
    expected = (0 + 1 / 1.01 + 4 / 1.01 + 0 + 25.0 + 0) / 6
    assert relmse(img, ref) == pytest.approx(expected, rel=1e-12)
    assert relmse(img, ref, eps=1.0) == pytest.approx((0 + 0.5 + 2 + 0 + 0.25 + 0) / 6, rel=1e-12)
    assert relmse(ref, ref) == 0.0
    # extra channels (alpha) are ignored
    assert relmse(np.concatenate([img, np.ones((1, 2, 1))], -1), ref) == pytest.approx(expected, rel=1e-12)
    assert mean_radiance(img) == pytest.approx(np.mean([1, 2, 3, 0, 0.5, 0.1]), rel=1e-12)
