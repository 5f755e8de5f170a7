"""Procedural surface textures: images with the statistics of real rooms, from a seed.

Each texture is an RGB image drawn from one texture *family* (plaster, concrete, brick,
wallpaper, wood, parquet, tiles, fabric, rug, picture, poster, books, clutter) with a few palette
colours and its own seed: ``texture_image(family, colors, seed, size)`` is a pure function
of them (cached), so an apartment looks the same wherever and whenever it is rendered.

Structure at every scale, not pixel noise: the base of every family is a periodic fractal
field whose amplitude spectrum falls as ``1 / f`` (power ``1 / f^2``, as in photographs of
natural and indoor scenes), over which the family draws its own structure (grain, planks,
seams, grout, motifs, spines). The fractal fields are periodic, and the layouts are laid on
whole periods, so repeating ("tiled") textures have no seams. Families meant to be mapped once
over a face (rugs, pictures, posters, books) need not tile.

``flat_share`` is the statistic the families are tuned for: the share of pixels of a render
whose luma gradient, after a Gaussian blur of 2 px, is under 1 grey level per pixel (80 % on
the builtin-textured apartments of generator 1, 29 % on real Kinect frames).

numpy and OpenCV only.
"""

from __future__ import annotations

import colorsys
import functools

import numpy as np

Color = tuple[float, float, float]

# Families that repeat over a surface (tileable) and those mapped once over a face.
TILED = ("plaster", "concrete", "brick", "stripes", "damask", "wood", "planks", "parquet", "tiles",
         "fabric", "laminate")
ONCE = ("rug", "picture", "poster", "books", "clutter")
FAMILIES = TILED + ONCE


# --- building blocks ----------------------------------------------------------------------------

@functools.lru_cache(maxsize=64)
def _amplitude(size: int, exponent: float, stretch: tuple[float, float], lowest: int) -> np.ndarray:
    """The amplitude spectrum ``float32 (size, size // 2 + 1)`` of ``fractal`` (rfft layout)."""
    fy = np.fft.fftfreq(size)[:, None] * size * stretch[1]
    fx = np.fft.rfftfreq(size)[None, :] * size * stretch[0]
    f = np.hypot(fx, fy)
    amp = np.where(f >= lowest, np.maximum(f, 1e-6) ** -exponent, 0.0).astype(np.float32)
    amp.setflags(write=False)
    return amp


def fractal(rng: np.random.Generator, size: int, *, exponent: float = 1.0, stretch: tuple[float, float] = (1.0, 1.0),
            lowest: int = 1) -> np.ndarray:
    """A periodic random field ``float32 (size, size)``, zero mean and unit deviation, whose
    amplitude spectrum falls as ``1 / f^exponent`` from ``lowest`` cycles per image on.

    ``stretch`` (sx, sy) scales the frequencies along x and y: (1, 8) gives a field that
    varies slowly along y, fibres along x... i.e. streaks running along y (wood grain).
    """
    amp = _amplitude(size, float(exponent), (float(stretch[0]), float(stretch[1])), int(lowest))
    spec = np.empty(amp.shape, np.complex64)
    spec.real = rng.standard_normal(amp.shape, dtype=np.float32)
    spec.imag = rng.standard_normal(amp.shape, dtype=np.float32)
    spec *= amp
    field = np.fft.irfft2(spec, s=(size, size)).astype(np.float32, copy=False)
    field -= field.mean()
    std = field.std()
    return field / std if std > 0 else field


def _detail(rng: np.random.Generator, size: int) -> np.ndarray:
    """Surface detail: a 1/f field from 2 cycles per texture up (wavelengths from about half a
    metre down), the wear, stains and unevenness that keep real surfaces from being flat."""
    return fractal(rng, size, exponent=1.0, lowest=2)


def _mix(a: Color, b: Color, t) -> np.ndarray:
    """Per-pixel blend of colours a and b by ``t`` (H, W) in 0..1 -> (H, W, 3)."""
    a, b = np.asarray(a, np.float32), np.asarray(b, np.float32)
    t = np.clip(t, 0.0, 1.0)[..., None]
    return a * (1.0 - t) + b * t


def _shade(img: np.ndarray, field: np.ndarray, amount: float) -> np.ndarray:
    """Multiply an image (H, W, 3) by ``1 + amount * field``."""
    return img * (1.0 + amount * field)[..., None]


def _jitter(rng: np.random.Generator, color: Color, amount: float) -> np.ndarray:
    """A colour varied in brightness and a little in hue (a plank, a tile, a brick)."""
    h, s, v = colorsys.rgb_to_hsv(*np.clip(color, 0, 1))
    h = (h + rng.normal(0.0, amount * 0.15)) % 1.0
    s = float(np.clip(s * (1.0 + rng.normal(0.0, amount)), 0.0, 1.0))
    v = float(np.clip(v * (1.0 + rng.normal(0.0, amount)), 0.0, 1.0))
    return np.asarray(colorsys.hsv_to_rgb(h, s, v), np.float32)


def _coords(size: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (y, x) in 0..1, float32 (size, size) each."""
    v = (np.arange(size, dtype=np.float32) + 0.5) / size
    return np.meshgrid(v, v, indexing="ij")


def _grain(rng: np.random.Generator, size: int, light: Color, dark: Color, *, rings: float) -> np.ndarray:
    """Wood grain running along x: warped growth rings plus fibres, tileable."""
    y, x = _coords(size)
    warp = fractal(rng, size, exponent=1.6, stretch=(4.0, 1.0), lowest=1)
    fibres = fractal(rng, size, exponent=0.8, stretch=(12.0, 1.0), lowest=2)
    phase = rings * y + 0.9 * warp + 0.15 * np.sin(2 * np.pi * (x + 0.3 * warp))
    ring = 0.5 + 0.5 * np.sin(2 * np.pi * phase)
    t = 0.75 * ring ** 2 + 0.35 * (0.5 + 0.35 * fibres) - 0.1
    img = _mix(light, dark, t)
    return _shade(img, _detail(rng, size), 0.06)


# --- the families -------------------------------------------------------------------------------

def _plaster(rng, size, colors):
    base = np.asarray(colors[0], np.float32)
    img = np.broadcast_to(base, (size, size, 3)).copy()
    # Trowel strokes (large, anisotropic), a 1/f unevenness, an orange-peel stipple of a few
    # centimetres, and a little fine sand.
    strokes = fractal(rng, size, exponent=1.2, stretch=(1.0, 2.5))
    peel = fractal(rng, size, exponent=0.7, lowest=12)
    sand = fractal(rng, size, exponent=0.5, lowest=size // 8)
    img = _shade(img, 0.035 * strokes + 0.05 * _detail(rng, size) + 0.06 * peel + 0.03 * sand, 1.0)
    return img


def _concrete(rng, size, colors):
    img = _plaster(rng, size, colors)
    img = _shade(img, _detail(rng, size), 0.08)
    # Pores: small dark pits; formwork seams every half texture.
    n = int(size * size / 900)
    ys, xs = rng.integers(0, size, n), rng.integers(0, size, n)
    rs = rng.uniform(0.6, 2.2, n) * size / 512
    import cv2

    pits = np.zeros((size, size), np.float32)
    for yy, xx, rr in zip(ys, xs, rs):
        cv2.circle(pits, (int(xx), int(yy)), max(int(round(rr)), 1), 1.0, -1, lineType=cv2.LINE_AA)
    img *= (1.0 - 0.35 * pits)[..., None]
    seam = np.zeros(size, np.float32)
    seam[[0, size // 2]] = 0.25
    img *= (1.0 - seam)[:, None, None]
    img *= (1.0 - seam)[None, :, None]
    return img


def _brick(rng, size, colors):
    mortar = np.asarray(colors[1] if len(colors) > 1 else (0.75, 0.72, 0.68), np.float32)
    rows, per_row = 16, 4  # a 512 px texture over ~1.1 m: bricks of ~27 x 7 cm
    h, w = size // rows, size // per_row
    img = np.empty((size, size, 3), np.float32)
    joint = max(size // 128, 2)
    for r in range(rows):
        off = (w // 2) * (r % 2)
        for c in range(per_row + 1):
            x0 = c * w - off
            col = _jitter(rng, colors[0], 0.18)
            xs = np.arange(x0, x0 + w) % size
            img[r * h:(r + 1) * h, xs] = col
    img = _shade(img, fractal(rng, size, exponent=1.0), 0.12)
    img = _shade(img, fractal(rng, size, exponent=0.6, lowest=size // 16), 0.08)
    y = np.arange(size)
    mask = np.zeros((size, size), bool)
    mask[(y % h) < joint] = True
    for r in range(rows):
        off = (w // 2) * (r % 2)
        for c in range(per_row + 1):
            xs = (np.arange(c * w - off, c * w - off + joint)) % size
            mask[r * h:(r + 1) * h, xs] = True
    img[mask] = _shade(np.broadcast_to(mortar, (size, size, 3)).copy(), fractal(rng, size), 0.1)[mask]
    return img


def _stripes(rng, size, colors):
    """Striped wallpaper: a period of 12-25 cm of stripes of two colours and a thin accent line,
    a fine print within the stripes, paper mottling."""
    a = np.asarray(colors[0], np.float32)
    b = np.asarray(colors[1] if len(colors) > 1 else _jitter(rng, colors[0], 0.3), np.float32)
    period = size // int(rng.choice([4, 8]))
    cuts = np.sort(rng.choice(np.arange(4, period - 4), size=int(rng.integers(1, 4)) * 2 - 1, replace=False))
    t = np.zeros(period, np.float32)
    for k, (lo, hi) in enumerate(zip([0, *cuts], [*cuts, period])):
        t[lo:hi] = k % 2
    line = int(rng.integers(period))
    t[line:line + max(period // 40, 1)] = 0.5
    stripe = np.tile(t, size // period)
    img = _mix(a, b, np.broadcast_to(stripe[None, :], (size, size)))
    y, x = _coords(size)
    fine = np.sin(2 * np.pi * (size // 16) * x) * np.sin(2 * np.pi * (size // 16) * y)
    img = _shade(img, fine, 0.05)
    img = _shade(img, _detail(rng, size), 0.06)
    return _shade(img, fractal(rng, size, exponent=1.0), 0.05)


def _damask(rng, size, colors):
    """Wallpaper with a motif on a half-drop repeat, printed over mottled paper."""
    import cv2

    paper, ink = colors[0], colors[1] if len(colors) > 1 else _jitter(rng, colors[0], 0.4)
    n = int(rng.choice([4, 8]))
    cell = size // n
    motif = np.zeros((cell, cell), np.float32)
    c = cell // 2
    kind = int(rng.integers(3))
    for _ in range(int(rng.integers(3, 7))):
        ax, ay = int(rng.uniform(0.08, 0.4) * cell), int(rng.uniform(0.08, 0.4) * cell)
        ang = float(rng.uniform(0, 180))
        dy = int(rng.uniform(-0.25, 0.25) * cell)
        if kind == 0:  # mirrored leaves
            for s in (-1, 1):
                cv2.ellipse(motif, (c + s * ax // 2, c + dy), (max(ax // 2, 1), max(ay // 3, 1)), s * ang, 0, 360, 1.0,
                            -1, lineType=cv2.LINE_AA)
        elif kind == 1:  # diamonds and rings
            pts = np.array([[c, c - ay], [c + ax, c], [c, c + ay], [c - ax, c]], np.int32)
            cv2.polylines(motif, [pts], True, 1.0, max(cell // 40, 1), lineType=cv2.LINE_AA)
            cv2.circle(motif, (c, c + dy), max(ax // 3, 1), 1.0, max(cell // 50, 1), lineType=cv2.LINE_AA)
        else:  # dots and petals
            for k in range(int(rng.integers(4, 9))):
                a = 2 * np.pi * k / 8
                cv2.circle(motif, (int(c + ax * np.cos(a)), int(c + ay * np.sin(a))), max(cell // 16, 1), 1.0, -1,
                           lineType=cv2.LINE_AA)
    motif = np.clip(motif, 0, 1)
    sheet = np.tile(motif, (n, n))
    half = np.roll(np.tile(motif, (n, n)), cell // 2, axis=0)
    cols = (np.arange(size) // cell) % 2 == 1
    sheet[:, cols] = half[:, cols]
    img = _mix(paper, ink, 0.85 * sheet)
    img = _shade(img, _detail(rng, size), 0.07)
    return _shade(img, fractal(rng, size, exponent=1.0), 0.06)


def _wood(rng, size, colors):
    light = colors[0]
    dark = colors[1] if len(colors) > 1 else tuple(0.6 * np.asarray(light))
    return _grain(rng, size, light, dark, rings=float(rng.integers(8, 16)))


def _planks(rng, size, colors, *, rows: int = 0):
    """Floor boards: staggered planks along x, each cut from its own grain, dark seams."""
    light = colors[0]
    dark = colors[1] if len(colors) > 1 else tuple(0.6 * np.asarray(light))
    rows = rows or int(rng.choice([4, 8]))
    h = size // rows
    grain = _grain(rng, size, light, dark, rings=float(rng.integers(6, 14)))
    twice = np.tile(grain, (2, 2, 1))  # each plank is a window at its own offset into the grain
    img = np.empty((size, size, 3), np.float32)
    seam = max(size // 256, 1)
    mask = np.zeros((size, size), bool)
    for r in range(rows):
        cuts = np.sort(rng.choice(np.arange(size // 8, size, size // 8), size=int(rng.integers(1, 3)), replace=False))
        start = int(rng.integers(size))
        edges = [0, *cuts.tolist(), size]
        for a, b in zip(edges[:-1], edges[1:]):
            tint = 1.0 + rng.normal(0.0, 0.1)
            xs = (np.arange(a, b) + start) % size
            oy, ox = int(rng.integers(size)), int(rng.integers(size))
            img[r * h:(r + 1) * h, xs] = twice[oy:oy + h, ox:ox + len(xs)] * tint
            mask[r * h:(r + 1) * h, xs[:seam]] = True
        mask[r * h:r * h + seam] = True
    img[mask] *= 0.45
    return img


def _parquet(rng, size, colors):
    """Basket-weave parquet: squares of slats, alternately along x and along y."""
    light = colors[0]
    dark = colors[1] if len(colors) > 1 else tuple(0.6 * np.asarray(light))
    squares = int(rng.choice([4, 8]))
    cell = size // squares
    slats = int(rng.choice([3, 4]))
    grain = _grain(rng, size, light, dark, rings=float(rng.integers(8, 16)))
    twice = np.tile(grain, (2, 2, 1))
    img = np.empty((size, size, 3), np.float32)
    seam = max(size // 256, 1)
    for i in range(squares):
        for j in range(squares):
            oy, ox = int(rng.integers(size)), int(rng.integers(size))
            src = twice[oy:oy + cell, ox:ox + cell]
            block = src if (i + j) % 2 == 0 else src.transpose(1, 0, 2)
            block = block.copy()
            w = cell // slats
            for s in range(slats):
                sl = slice(s * w, (s + 1) * w)
                tint = 1.0 + rng.normal(0.0, 0.09)
                if (i + j) % 2 == 0:
                    block[sl] *= tint
                    block[s * w:s * w + seam] *= 0.5
                else:
                    block[:, sl] *= tint
                    block[:, s * w:s * w + seam] *= 0.5
            img[i * cell:(i + 1) * cell, j * cell:(j + 1) * cell] = block
    return img


def _tiles(rng, size, colors):
    """Square tiles with grout, per-tile colour, glaze mottling; a checker of two colours or one."""
    n = int(rng.choice([2, 4, 8]))
    cell = size // n
    grout = np.asarray(colors[2] if len(colors) > 2 else (0.55, 0.55, 0.53), np.float32)
    checker = len(colors) > 1 and rng.uniform() < 0.5
    img = np.empty((size, size, 3), np.float32)
    for i in range(n):
        for j in range(n):
            base = colors[(i + j) % 2] if checker else colors[0]
            img[i * cell:(i + 1) * cell, j * cell:(j + 1) * cell] = _jitter(rng, base, 0.1)
    img = _shade(img, _detail(rng, size), 0.1)
    img = _shade(img, fractal(rng, size, exponent=0.6, lowest=n * 2), 0.05)
    g = max(size // 128, 2)
    y = np.arange(size)
    mask = ((y % cell) < g)[:, None] | ((y % cell) < g)[None, :]
    img[mask] = grout
    return img


def _fabric(rng, size, colors):
    """Woven fabric or carpet: a visible weave (a few millimetres to 2 cm), a tweed of two
    yarns, mottling and wear."""
    y, x = _coords(size)
    k = int(rng.choice([16, 24, 32]))
    weave = np.sin(2 * np.pi * k * x) * np.sin(2 * np.pi * k * y)
    a = colors[0]
    b = colors[1] if len(colors) > 1 else _jitter(rng, a, 0.25)
    tweed = fractal(rng, size, exponent=0.8, stretch=(1.0, 3.0), lowest=4)
    img = _mix(a, b, 0.5 + 0.35 * tweed)
    img = _shade(img, weave, 0.08)
    img = _shade(img, _detail(rng, size), 0.08)
    return _shade(img, fractal(rng, size, exponent=1.0), 0.06)


def _laminate(rng, size, colors):
    """Painted or laminated boards: a flat colour with brush / roller marks and wear."""
    img = np.broadcast_to(np.asarray(colors[0], np.float32), (size, size, 3)).copy()
    img = _shade(img, fractal(rng, size, exponent=1.0, stretch=(1.0, 6.0)), 0.07)
    img = _shade(img, _detail(rng, size), 0.06)
    return _shade(img, fractal(rng, size, exponent=1.0), 0.05)


def _rug(rng, size, colors):
    """A rug mapped once over its face: borders, a field of repeated medallions, wool."""
    import cv2

    field, border = colors[0], colors[1] if len(colors) > 1 else _jitter(rng, colors[0], 0.4)
    accent = colors[2] if len(colors) > 2 else _jitter(rng, border, 0.4)
    img = np.broadcast_to(np.asarray(field, np.float32), (size, size, 3)).copy()
    bands = int(rng.integers(1, 4))
    pos = 0
    for b in range(bands):
        w = int(rng.uniform(0.03, 0.07) * size)
        col = border if b % 2 == 0 else accent
        cv2.rectangle(img, (pos, pos), (size - 1 - pos, size - 1 - pos), tuple(map(float, col)), w)
        pos += w + int(rng.uniform(0.01, 0.03) * size)
    n = int(rng.integers(2, 6))
    step = (size - 2 * pos) / n
    for i in range(n):
        for j in range(n):
            cx, cy = int(pos + (j + 0.5) * step), int(pos + (i + 0.5) * step)
            r = int(step * rng.uniform(0.2, 0.45))
            pts = np.array([[cx, cy - r], [cx + r, cy], [cx, cy + r], [cx - r, cy]], np.int32)
            cv2.fillConvexPoly(img, pts, tuple(map(float, accent if (i + j) % 2 else border)), lineType=cv2.LINE_AA)
            cv2.circle(img, (cx, cy), max(r // 3, 1), tuple(map(float, field)), -1, lineType=cv2.LINE_AA)
    wool = _fabric(rng, size, [(0.5, 0.5, 0.5), (0.55, 0.55, 0.55)]) / 0.5
    return img * wool


def _painting(rng, size, colors):
    """A painting: a fractal colour field with strokes, shapes and a horizon, in a frame."""
    import cv2

    pal = [np.asarray(c, np.float32) for c in colors] or [np.array([0.5, 0.5, 0.5], np.float32)]
    t1, t2 = fractal(rng, size, exponent=1.6), fractal(rng, size, exponent=1.3)
    img = _mix(pal[0], pal[1 % len(pal)], 0.5 + 0.3 * t1)
    img = img * (1.0 - 0.3 * np.clip(0.5 + 0.3 * t2, 0, 1))[..., None] + 0.3 * pal[2 % len(pal)] * np.clip(0.5 + 0.3 * t2, 0, 1)[..., None]
    if rng.uniform() < 0.5:  # a landscape: a horizon line
        hy = int(rng.uniform(0.35, 0.7) * size)
        img[hy:] = img[hy:] * 0.7 + 0.3 * pal[-1]
    for _ in range(int(rng.integers(2, 9))):
        col = tuple(float(v) for v in _jitter(rng, pal[int(rng.integers(len(pal)))], 0.3))
        c = (int(rng.integers(size)), int(rng.integers(size)))
        if rng.uniform() < 0.5:
            cv2.circle(img, c, int(rng.uniform(0.03, 0.2) * size), col, -1, lineType=cv2.LINE_AA)
        else:
            d = (int(rng.uniform(0.05, 0.4) * size), int(rng.uniform(0.05, 0.4) * size))
            cv2.rectangle(img, c, (c[0] + d[0], c[1] + d[1]), col, -1)
    return img


def _poster(rng, size, colors):
    """A graphic poster: flat blocks, a big shape, rows of 'text'."""
    import cv2

    pal = [tuple(float(v) for v in c) for c in colors]
    img = np.broadcast_to(np.asarray(pal[0], np.float32), (size, size, 3)).copy()
    cv2.circle(img, (int(rng.uniform(0.3, 0.7) * size), int(rng.uniform(0.25, 0.5) * size)),
               int(rng.uniform(0.15, 0.3) * size), pal[1 % len(pal)], -1, lineType=cv2.LINE_AA)
    band = int(rng.uniform(0.55, 0.7) * size)
    cv2.rectangle(img, (0, band), (size, band + int(0.06 * size)), pal[2 % len(pal)], -1)
    ink = tuple(0.15 * np.asarray(pal[0]))
    y = band + int(0.1 * size)
    while y < size * 0.93:
        x = int(0.08 * size)
        while x < size * 0.9:
            w = int(rng.uniform(0.02, 0.09) * size)
            cv2.rectangle(img, (x, y), (min(x + w, int(0.92 * size)), y + max(size // 60, 2)), ink, -1)
            x += w + max(size // 60, 2)
        y += max(size // 25, 4)
    return _shade(img, fractal(rng, size, exponent=1.0), 0.04)


def _framed(rng, size, colors, inner):
    """``inner`` (a painting or poster) with a passe-partout and a wooden or painted frame."""
    frame_w = int(rng.uniform(0.04, 0.09) * size)
    mat_w = int(rng.uniform(0.0, 0.1) * size)
    frame = _wood(rng, size, [colors[-1], tuple(0.5 * np.asarray(colors[-1]))]) if rng.uniform() < 0.6 else \
        _laminate(rng, size, [(0.1, 0.1, 0.1) if rng.uniform() < 0.5 else (0.85, 0.83, 0.78)])
    out = frame.copy()
    m = frame_w
    out[m:size - m, m:size - m] = (0.92, 0.9, 0.86)
    m2 = frame_w + mat_w
    out[m2:size - m2, m2:size - m2] = inner[m2:size - m2, m2:size - m2]
    out[m:m + max(size // 128, 1), m:size - m] *= 0.6  # the frame's shadow on the picture
    return out


def _books(rng, size, colors):
    """Book spines on a shelf, seen from the front: mapped once over a row of books."""
    pal = [np.asarray(c, np.float32) for c in colors]
    img = np.empty((size, size, 3), np.float32)
    img[:] = 0.06  # the shelf's shadowed back, above short books
    x = 0
    while x < size:
        w = int(rng.uniform(0.015, 0.05) * size)
        top = int(rng.uniform(0.0, 0.3) * size)
        if rng.uniform() < 0.06:  # a gap
            x += w
            continue
        col = _jitter(rng, pal[int(rng.integers(len(pal)))], 0.25)
        spine = np.broadcast_to(col, (size - top, min(w, size - x), 3)).copy()
        # Bands and a title block, a shaded rounded spine.
        for _ in range(int(rng.integers(0, 3))):
            b = int(rng.uniform(0.05, 0.9) * (size - top))
            spine[b:b + max(size // 80, 1)] = spine[b:b + max(size // 80, 1)] * 0.5 + 0.45
        tb = int(rng.uniform(0.2, 0.5) * (size - top))
        spine[tb:tb + int(0.25 * (size - top)), w // 4:max(w * 3 // 4, w // 4 + 1)] *= 0.55
        shade = 1.0 - 0.35 * ((np.arange(spine.shape[1]) + 0.5) / max(w, 1) - 0.5) ** 2 * 4
        img[top:, x:x + spine.shape[1]] = spine * shade[None, :, None]
        x += w
    return _shade(img, fractal(rng, size, exponent=1.0), 0.05)


def _clutter(rng, size, colors):
    """Small objects (boxes, tins, stacks of paper) on furniture: printed or plain."""
    choice = rng.uniform()
    if choice < 0.4:
        return _poster(rng, size, colors)
    if choice < 0.7:
        return _painting(rng, size, colors)
    return _fabric(rng, size, colors)


_MAKERS = {
    "plaster": _plaster, "concrete": _concrete, "brick": _brick, "stripes": _stripes, "damask": _damask,
    "wood": _wood, "planks": _planks, "parquet": _parquet, "tiles": _tiles, "fabric": _fabric,
    "laminate": _laminate, "rug": _rug, "books": _books, "clutter": _clutter,
    "picture": lambda rng, size, colors: _framed(rng, size, colors, _painting(rng, size, colors)),
    "poster": lambda rng, size, colors: _framed(rng, size, colors, _poster(rng, size, colors)),
}


@functools.lru_cache(maxsize=256)
def texture_image(family: str, colors: tuple[Color, ...], seed: int, size: int = 256) -> np.ndarray:
    """The texture ``uint8 (size, size, 3)`` RGB of ``family`` in ``colors`` from ``seed``.

    Deterministic (the same arguments give the same pixels with the same numpy and OpenCV
    builds) and cached; the returned array is read-only.
    """
    if family not in _MAKERS:
        raise ValueError(f"unknown texture family {family!r} (known: {', '.join(FAMILIES)})")
    if not colors:
        raise ValueError("a texture needs at least one colour")
    rng = np.random.default_rng([int(seed), FAMILIES.index(family), int(size)])
    img = _MAKERS[family](rng, int(size), tuple(tuple(float(v) for v in c) for c in colors))
    out = np.clip(np.rint(np.asarray(img, np.float32) * 255.0), 0, 255).astype(np.uint8)
    out.setflags(write=False)
    return out


def png_bytes(image: np.ndarray) -> bytes:
    """An RGB image as PNG bytes (fast compression: MuJoCo decodes them once per model)."""
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(image[:, :, ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise ValueError("PNG encoding failed")
    return buf.tobytes()


def flat_share(rgb: np.ndarray, *, blur_px: float = 2.0, threshold: float = 1.0) -> float:
    """Share of pixels whose luma gradient (grey levels per pixel, central differences) after a
    Gaussian blur of ``blur_px`` is under ``threshold``: how much of an image is featureless."""
    import cv2

    grey = cv2.cvtColor(np.ascontiguousarray(rgb, np.uint8), cv2.COLOR_RGB2GRAY).astype(np.float32)
    grey = cv2.GaussianBlur(grey, (0, 0), blur_px)
    gy, gx = np.gradient(grey)
    return float((np.hypot(gx, gy) < threshold).mean())
