"""Procedural textures of the user-scene builders, made with numpy (no downloads, no bpy).

Every function returns (H, W, 4) float32 arrays in Blender's ``Image.pixels`` order: row 0 is the
BOTTOM row (v = 0), values in [0, 1]. Colour images are sRGB-encoded (what a byte image in the sRGB
colour space stores); data images (roughness, height, normal maps) are linear, for "Non-Color".
Every pattern is periodic over the image (REPEAT shows no seam) and deterministic (seeded).
"""
import numpy as np


def srgb_encode(linear):
    """Linear [0, 1] -> sRGB-encoded [0, 1] (the IEC 61966-2-1 curve)."""
    x = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def rgba(rgb, alpha=None, encode=True):
    """(H, W, 3) colour (+ (H, W) alpha) -> (H, W, 4) float32 pixels; encode=True sRGB-encodes rgb."""
    rgb = srgb_encode(rgb) if encode else np.clip(rgb, 0.0, 1.0)
    a = np.ones(rgb.shape[:2]) if alpha is None else np.clip(alpha, 0.0, 1.0)
    return np.ascontiguousarray(np.concatenate([rgb, a[..., None]], axis=-1), dtype=np.float32)


def gray(values):
    """(H, W) data values -> (H, W, 4) grey pixels (for Non-Color images)."""
    v = np.clip(values, 0.0, 1.0)[..., None]
    return rgba(np.repeat(v, 3, axis=-1), encode=False)


def uv_grid(height, width):
    """Pixel-centre texture coordinates u (H, W) and v (H, W) in [0, 1), v = 0 at row 0 (the bottom)."""
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    return np.meshgrid(u, v)


def value_noise(height, width, cells, seed, octaves=1, gain=0.5):
    """Tileable fractal value noise in [0, 1]: random values on a periodic (cells_v, cells_u) lattice,
    smoothstep-interpolated; each further octave doubles the lattice and scales its weight by gain."""
    rng = np.random.default_rng(seed)
    out = np.zeros((height, width))
    total, amp = 0.0, 1.0
    for octave in range(int(octaves)):
        cv, cu = int(cells[0]) << octave, int(cells[1]) << octave
        lattice = rng.random((cv, cu))
        y = (np.arange(height) + 0.5) / height * cv
        x = (np.arange(width) + 0.5) / width * cu
        y0, x0 = np.floor(y).astype(np.int64), np.floor(x).astype(np.int64)
        fy, fx = y - y0, x - x0
        fy, fx = fy * fy * (3 - 2 * fy), fx * fx * (3 - 2 * fx)
        y0, x0 = y0 % cv, x0 % cu
        y1, x1 = (y0 + 1) % cv, (x0 + 1) % cu
        top = lattice[np.ix_(y0, x0)] * (1 - fx) + lattice[np.ix_(y0, x1)] * fx
        bottom = lattice[np.ix_(y1, x0)] * (1 - fx) + lattice[np.ix_(y1, x1)] * fx
        out += amp * (top * (1 - fy[:, None]) + bottom * fy[:, None])
        total += amp
        amp *= gain
    return out / total


def smoothstep(edge0, edge1, x):
    t = np.clip((np.asarray(x) - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def normal_map(height, strength):
    """Tangent-space normal map (OpenGL convention, as Blender's Normal Map node: +X = +u, +Y = +v)
    of a periodic height field (H, W); strength scales the slopes (height units per pixel)."""
    dx = (np.roll(height, -1, axis=1) - np.roll(height, 1, axis=1)) * 0.5 * strength
    dy = (np.roll(height, -1, axis=0) - np.roll(height, 1, axis=0)) * 0.5 * strength
    n = np.stack([-dx, -dy, np.ones_like(height)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return rgba(n * 0.5 + 0.5, encode=False)


def _lerp(a, b, t):
    t = np.asarray(t)[..., None]
    return np.asarray(a) * (1 - t) + np.asarray(b) * t


def wood_planks(size=512, rows=8, per_row=2, seed=1):
    """Floor boards: ``rows`` boards across v, ``per_row`` along u, staggered per row, with grain and
    dark gaps. Returns (colour, roughness) pixels."""
    rng = np.random.default_rng(seed)
    u, v = uv_grid(size, size)
    row = np.floor(v * rows).astype(np.int64)
    offset = rng.random(rows)[row]
    along = u * per_row + offset
    board = np.floor(along).astype(np.int64) % per_row
    across = v * rows - row  # 0..1 across a board
    tone = rng.random((rows, per_row))[row, board]
    phase = rng.random((rows, per_row))[row, board]
    warp = value_noise(size, size, (rows * 4, per_row * 2), seed + 1, octaves=3)
    grain = 0.5 + 0.5 * np.sin(2 * np.pi * (across * 2.5 + 3.0 * warp + 5.0 * phase))
    grain = grain ** 3
    fine = value_noise(size, size, (rows * 32, per_row * 4), seed + 2, octaves=2)
    light, dark = (0.42, 0.24, 0.11), (0.17, 0.08, 0.035)
    colour = _lerp(light, dark, np.clip(0.55 * grain + 0.35 * tone + 0.2 * fine - 0.05, 0, 1))
    gap = np.minimum(np.minimum(across, 1 - across) * size / rows,
                     np.minimum(along % 1.0, 1 - along % 1.0) * size / per_row)  # pixels to an edge
    gap_mask = 1.0 - smoothstep(0.6, 1.6, gap)
    colour = _lerp(colour, (0.03, 0.015, 0.008), gap_mask)
    roughness = 0.32 + 0.12 * grain + 0.08 * (fine - 0.5)
    roughness = roughness * (1 - gap_mask) + 0.85 * gap_mask
    return rgba(colour), gray(roughness)


def bricks(size=512, rows=16, cols=4, seed=2):
    """Running-bond bricks with recessed mortar. Returns (colour, normal map) pixels."""
    rng = np.random.default_rng(seed)
    u, v = uv_grid(size, size)
    row = np.floor(v * rows).astype(np.int64)
    along = u * cols + 0.5 * (row % 2)
    col = np.floor(along).astype(np.int64) % cols
    fu, fv = along % 1.0, v * rows - row
    # distance to the brick's edge in pixels (mortar joints are about 3 pixels wide)
    edge = np.minimum(np.minimum(fu, 1 - fu) * size / cols, np.minimum(fv, 1 - fv) * size / rows)
    brick = smoothstep(1.5, 3.5, edge)
    tones = rng.random((rows, cols))[row, col]
    speckle = value_noise(size, size, (64, 64), seed + 1, octaves=3)
    base = _lerp((0.36, 0.09, 0.045), (0.5, 0.2, 0.1), tones)
    base = base * (0.8 + 0.4 * speckle[..., None])
    mortar = np.asarray((0.33, 0.31, 0.28)) * (0.85 + 0.3 * speckle[..., None])
    colour = _lerp(mortar, base, brick)
    height = brick * (0.8 + 0.2 * speckle) + 0.1 * speckle
    return rgba(colour), normal_map(height, strength=1.2)


def plaster(size=512, paint=(0.62, 0.57, 0.48), seed=3):
    """Painted plaster: a mottled paint colour and a fine bumpy surface. Returns (colour, normal map)."""
    mottle = value_noise(size, size, (4, 4), seed, octaves=4)
    colour = np.asarray(paint) * (0.9 + 0.16 * mottle[..., None])
    bumps = value_noise(size, size, (16, 16), seed + 1, octaves=5, gain=0.6)
    return rgba(colour), normal_map(bumps, strength=6.0)


def rug(width=256, height=384, seed=4):
    """A rug's whole face (not tiled): a red border, a cream line and a blue field with a
    diamond lattice, fibre noise over all."""
    u, v = uv_grid(height, width)
    x, y = u * width / height, v  # same units along both sides
    edge = np.minimum(np.minimum(x, width / height - x), np.minimum(y, 1 - y))
    fibre = value_noise(height, width, (96, 64), seed, octaves=2)
    red, cream, blue = np.array((0.35, 0.04, 0.03)), np.array((0.65, 0.55, 0.38)), np.array((0.04, 0.07, 0.2))
    lattice = np.abs((u * 4) % 1.0 - 0.5) + np.abs((v * 6) % 1.0 - 0.5)
    field = _lerp(blue, red, smoothstep(0.22, 0.2, lattice))
    field = _lerp(field, cream, smoothstep(0.09, 0.07, lattice))
    colour = _lerp(red, cream, smoothstep(0.075, 0.08, edge))
    colour = _lerp(colour, field, smoothstep(0.095, 0.1, edge))
    return rgba(colour * (0.8 + 0.35 * fibre[..., None]))


def brushed_roughness(size=256, mean=0.25, spread=0.1, seed=5):
    """Brushed-metal roughness: fine streaks along u around ``mean`` (Non-Color values)."""
    streaks = value_noise(size, size, (128, 2), seed, octaves=3)
    smudge = value_noise(size, size, (4, 4), seed + 1, octaves=2)
    return gray(mean + spread * (1.4 * (streaks - 0.5) + 0.8 * (smudge - 0.5)))


def tread(size=256, grooves=24, seed=6):
    """A tyre tread's height (Non-Color): chevron grooves along u, symmetric about v = 0.5."""
    u, v = uv_grid(size, size)
    wave = (u * grooves + np.abs(v - 0.5) * 3.0) % 1.0
    ridge = smoothstep(0.15, 0.3, wave) * (1 - smoothstep(0.6, 0.75, wave))
    grit = value_noise(size, size, (64, 64), seed, octaves=2)
    return gray(0.15 + 0.7 * ridge + 0.15 * grit)


def leaf(size=256, seed=7):
    """One leaf over the whole image, stem at v = 0 and tip at v = 1: colour with a midrib and side
    veins, alpha 1 on the leaf and 0 around it (antialiased edge). Outside the leaf the colour is the
    leaf's own green, so filtering at the edge shows no dark fringe."""
    u, v = uv_grid(size, size)
    x = u - 0.5
    s = np.clip((v - 0.12) / 0.84, 0.0, 1.0)
    half_width = 0.4 * np.sin(np.pi * s) ** 0.85 * (1.0 - 0.3 * s)
    half_width = np.where((v > 0.12) & (v < 0.96), half_width, 0.0)
    blade = np.clip((half_width - np.abs(x)) * size + 0.5, 0.0, 1.0)
    stem = np.clip((0.012 - np.abs(x)) * size + 0.5, 0.0, 1.0) * (v > 0.02) * (v < 0.2)
    alpha = np.maximum(blade, stem)
    mottle = value_noise(size, size, (8, 8), seed, octaves=3)
    colour = _lerp((0.05, 0.16, 0.02), (0.12, 0.28, 0.04), mottle)
    midrib = smoothstep(0.012, 0.004, np.abs(x))
    veins = smoothstep(0.06, 0.0, np.abs((v - 1.3 * np.abs(x)) * 9.0 % 1.0 - 0.5) - 0.44)
    veins *= smoothstep(0.0, 0.03, np.abs(x)) * blade
    colour = _lerp(colour, (0.22, 0.36, 0.08), np.maximum(midrib, 0.6 * veins))
    colour = colour * (0.75 + 0.25 * smoothstep(0.0, 0.25, half_width - np.abs(x)))[..., None]
    return rgba(colour, alpha)


def ground(size=512, seed=8):
    """Grass and bare soil in patches, with fine speckle."""
    patches = value_noise(size, size, (6, 6), seed, octaves=4)
    speckle = value_noise(size, size, (128, 128), seed + 1, octaves=2)
    colour = _lerp((0.14, 0.09, 0.05), (0.06, 0.14, 0.03), smoothstep(0.42, 0.58, patches))
    return rgba(colour * (0.7 + 0.6 * speckle[..., None]))
