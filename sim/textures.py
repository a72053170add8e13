"""Procedural textures (NumPy only): rich, non-repeating patterns so structure from motion has
something to hold on to, as the surfaces of real homes and offices do. Encoded as PNG bytes for
MuJoCo's in-memory assets."""

from __future__ import annotations

import struct
import zlib

import numpy as np


def png_bytes(img: np.ndarray) -> bytes:
    """Encode an ``(H, W, 3)`` uint8 image as PNG (no filters, zlib level 6)."""
    h, w, _ = img.shape
    raw = b"".join(b"\x00" + img[y].tobytes() for y in range(h))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")


def _smooth_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Value noise: random grid values, bilinearly upsampled, in [0, 1]."""
    grid = rng.random((cells + 1, cells + 1))
    x = np.linspace(0, cells, size, endpoint=False)
    i = x.astype(int)
    f = x - i
    f = f * f * (3 - 2 * f)
    a = grid[np.ix_(i, i)]
    b = grid[np.ix_(i, i + 1)]
    c = grid[np.ix_(i + 1, i)]
    d = grid[np.ix_(i + 1, i + 1)]
    fx, fy = f[None, :], f[:, None]
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy


def fractal_noise(rng: np.random.Generator, size: int, octaves: int = 5, base: int = 4) -> np.ndarray:
    out = np.zeros((size, size))
    amp, total = 1.0, 0.0
    for o in range(octaves):
        out += amp * _smooth_noise(rng, size, base * 2**o)
        total += amp
        amp *= 0.55
    return out / total


def palette(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.integers(20, 236, size=(n, 3)).astype(float)


def textured(rng: np.random.Generator, size: int = 512, shapes: int = 120) -> np.ndarray:
    """Coloured fractal noise overlaid with random discs, rectangles and strokes of many sizes."""
    cols = palette(rng, 3)
    n = fractal_noise(rng, size)[..., None]
    img = cols[0] * (1 - n) + cols[1] * n
    img += (fractal_noise(rng, size, octaves=4, base=16)[..., None] - 0.5) * 70
    for _ in range(shapes):
        colour = rng.integers(0, 256, 3)
        kind = rng.integers(3)
        cx, cy = rng.integers(0, size, 2)
        # sizes spread over a decade, so features exist at every viewing distance
        r = int(size * np.exp(rng.uniform(np.log(0.006), np.log(0.08)))) + 1
        x0, x1 = max(0, cx - 2 * r), min(size, cx + 2 * r + 1)
        y0, y1 = max(0, cy - 2 * r), min(size, cy + 2 * r + 1)
        yy, xx = np.mgrid[y0:y1, x0:x1]
        if kind == 0:
            mask = (xx - cx) ** 2 + (yy - cy) ** 2 < r * r
        elif kind == 1:
            mask = (abs(xx - cx) < r) & (abs(yy - cy) < max(1, int(r * rng.uniform(0.2, 1.0))))
        else:
            a = rng.uniform(0, np.pi)
            d = abs((xx - cx) * np.sin(a) - (yy - cy) * np.cos(a))
            along = abs((xx - cx) * np.cos(a) + (yy - cy) * np.sin(a))
            mask = (d < max(1, r // 6)) & (along < r * 2)
        patch = img[y0:y1, x0:x1]
        patch[mask] = patch[mask] * 0.3 + colour * 0.7
    return np.clip(img, 0, 255).astype(np.uint8)


def wood(rng: np.random.Generator, size: int = 512, planks: int = 6, grain: float = 40.0) -> np.ndarray:
    """Planks with grain: a floor (the defaults), or a table top seen close (more, finer grain)."""
    base = np.array([rng.uniform(90, 170), rng.uniform(60, 110), rng.uniform(30, 70)])
    yy, xx = np.mgrid[0:size, 0:size].astype(float)
    plank = (yy * planks // size).astype(int)
    offs = rng.random(planks + 1)[plank] * size
    lines = np.sin((xx + offs) / size * grain + fractal_noise(rng, size, 4, 2) * 12)
    shade = 0.8 + 0.25 * rng.random(planks + 1)[plank]
    img = base * (shade + 0.12 * lines)[..., None]
    img[(yy % (size // planks)) < 2] *= 0.4
    img += (fractal_noise(rng, size, 3, 32)[..., None] - 0.5) * 40
    if grain > 40:  # close up: the pores and streaks of the grain
        img *= (0.9 + 0.2 * fractal_noise(rng, size, 3, 96))[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)


def flat(colour: np.ndarray, size: int = 8) -> np.ndarray:
    return np.tile(np.asarray(colour, dtype=np.uint8), (size, size, 1))


# --- the "home" look: surfaces as homes and offices have them ------------------------------------
# Wood, woven cloth, printed paper and painted walls with a few framed pictures: structure that
# structure from motion can hold on to (grain, weave, print, edges) without the studio look's
# hundreds of saturated shapes, some of which look like the push target or the objects.

NATURAL = np.array(  # muted colours of cloth, paint and card: no saturated primaries
    [
        [176, 160, 138],
        [120, 134, 150],
        [150, 120, 110],
        [108, 128, 104],
        [196, 186, 170],
        [140, 110, 84],
        [90, 98, 120],
        [170, 150, 120],
        [128, 116, 140],
        [200, 196, 188],
    ],
    dtype=float,
)


def natural(rng: np.random.Generator) -> np.ndarray:
    return NATURAL[rng.integers(len(NATURAL))] * rng.uniform(0.85, 1.1, 3)


def _stripes(rng: np.random.Generator, size: int, colours: int) -> np.ndarray:
    """Which of ``colours`` each pixel row belongs to: stripes of irregular widths (a tartan's
    sett drawn at random, so the pattern never repeats exactly)."""
    out, y = np.zeros(size, int), 0
    while y < size:
        w = int(size * np.exp(rng.uniform(np.log(0.008), np.log(0.07))))
        out[y : y + w] = rng.integers(colours)
        y += max(1, w)
    return out


def cloth(rng: np.random.Generator, size: int = 512) -> np.ndarray:
    """A woven cloth: a tartan of a few muted colours in stripes of irregular widths, the weave's
    fine crosshatch, soft folds and a stain or two."""
    cols = np.stack([natural(rng) for _ in range(3)])
    yy, xx = np.mgrid[0:size, 0:size].astype(float)
    warp, weft = _stripes(rng, size, 3), _stripes(rng, size, 3)
    img = (cols[warp][None, :, :] + cols[weft][:, None, :]) / 2
    weave = np.sin(xx * np.pi / 1.5) * np.sin(yy * np.pi / 1.5)
    folds = fractal_noise(rng, size, 3, 2)
    img *= (0.8 + 0.35 * folds + 0.05 * weave)[..., None]
    for _ in range(int(rng.integers(0, 3))):  # stains
        cy, cx = rng.integers(0, size, 2)
        r = size * rng.uniform(0.02, 0.06)
        ring = np.exp(-(((yy - cy) ** 2 + (xx - cx) ** 2) / (r * r)))
        img *= (1 - 0.25 * ring)[..., None]
    img += (fractal_noise(rng, size, 2, 64)[..., None] - 0.5) * 18
    return np.clip(img, 0, 255).astype(np.uint8)


def paper(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """A printed page: off-white, lines of words (dark dashes) in a column or two, maybe a picture."""
    img = np.full((size, size, 3), rng.uniform(225, 245)) * np.array([1.0, 0.99, 0.95])
    img += (fractal_noise(rng, size, 2, 8)[..., None] - 0.5) * 10
    margin, line = int(size * 0.1), max(3, int(size * rng.uniform(0.025, 0.04)))
    columns = int(rng.integers(1, 3))
    col_w = (size - 2 * margin) // columns
    ink = rng.uniform(20, 70)
    for c in range(columns):
        x0 = margin + c * col_w
        for y in range(margin, size - margin - line, int(line * 1.7)):
            x = x0
            end = x0 + col_w - int(size * 0.03) - (int(rng.integers(0, col_w // 2)) if rng.random() < 0.15 else 0)
            while x < end:
                w = int(rng.integers(line, line * 4))
                img[y : y + line, x : min(x + w, end)] = ink
                x += w + max(2, line // 2)
    if rng.random() < 0.5:  # a picture in the page
        h = int(size * rng.uniform(0.2, 0.35))
        y0, x0 = int(rng.integers(margin, size - margin - h)), margin
        shade = 0.6 + 0.5 * fractal_noise(rng, size, 3, 3)[:h, : size - margin - x0, None]
        img[y0 : y0 + h, x0 : size - margin] = natural(rng) * shade
    return np.clip(img, 0, 255).astype(np.uint8)


def painted(rng: np.random.Generator, size: int = 768) -> np.ndarray:
    """A painted wall: one colour with the roller's faint texture, a skirting board and a few
    framed pictures."""
    img = natural(rng) * (0.95 + 0.1 * fractal_noise(rng, size, 4, 8))[..., None]
    img[-size // 14 :] = natural(rng) * 0.7  # the skirting board (the image's bottom is the floor)
    for _ in range(int(rng.integers(1, 4))):
        h, w = (int(size * v) for v in rng.uniform(0.12, 0.3, 2))
        y0, x0 = int(rng.integers(size // 10, size // 2)), int(rng.integers(0, size - w))
        frame = max(3, size // 120)
        img[y0 : y0 + h, x0 : x0 + w] = rng.uniform(20, 120, 3)
        inner = cloth(rng, 128) if rng.random() < 0.5 else paper(rng, 128)
        ys = np.linspace(0, 127, h - 2 * frame).astype(int)
        xs = np.linspace(0, 127, w - 2 * frame).astype(int)
        img[y0 + frame : y0 + h - frame, x0 + frame : x0 + w - frame] = inner[np.ix_(ys, xs)]
    return np.clip(img, 0, 255).astype(np.uint8)


def _paste(img: np.ndarray, patch: np.ndarray, cy: float, cx: float, angle: float) -> None:
    """``patch`` laid on ``img`` centred at (cy, cx), turned by ``angle`` (nearest pixel)."""
    ph, pw = patch.shape[:2]
    r = int(np.ceil(np.hypot(ph, pw) / 2))
    y0, y1 = max(0, int(cy) - r), min(img.shape[0], int(cy) + r)
    x0, x1 = max(0, int(cx) - r), min(img.shape[1], int(cx) + r)
    yy, xx = np.mgrid[y0:y1, x0:x1].astype(float)
    c, s = np.cos(angle), np.sin(angle)
    u = c * (xx - cx) + s * (yy - cy) + pw / 2
    v = -s * (xx - cx) + c * (yy - cy) + ph / 2
    inside = (u >= 0) & (u < pw) & (v >= 0) & (v < ph)
    img[y0:y1, x0:x1][inside] = patch[v[inside].astype(int), u[inside].astype(int)]


def home_table(rng: np.random.Generator, size: int = 1024) -> np.ndarray:
    """A table top as people have them: wood, often under a cloth, with a few sheets of paper, a
    magazine or a place mat lying on it."""
    img = wood(rng, size, planks=int(rng.integers(4, 9)), grain=rng.uniform(150, 260)).astype(float)
    if rng.random() < 0.6:  # a cloth over most of it
        m = int(size * rng.uniform(0.0, 0.08))
        img[m : size - m, m : size - m] = cloth(rng, size)[m : size - m, m : size - m]
    out = img.astype(np.uint8)
    for _ in range(int(rng.integers(1, 5))):
        side = int(size * rng.uniform(0.12, 0.22))
        sheet = paper(rng, side) if rng.random() < 0.7 else cloth(rng, side)
        _paste(out, sheet, rng.uniform(0.1, 0.9) * size, rng.uniform(0.1, 0.9) * size, rng.uniform(0, np.pi))
    return out


def home_object(rng: np.random.Generator, size: int = 128) -> np.ndarray:
    """Clutter's surface at home: card, wood, cloth or print."""
    kind = rng.integers(4)
    if kind == 0:
        return wood(rng, size)
    if kind == 1:
        return cloth(rng, size)
    if kind == 2:
        return paper(rng, size)
    card = natural(rng) * (0.9 + 0.2 * fractal_noise(rng, size, 3, 4))[..., None]
    return np.clip(card, 0, 255).astype(np.uint8)


# --- the "lived-in" look: the home look's materials, and the print and things a used table has ---
# Session 7's check found the home look's plain tartans and wood too smooth for structure from
# motion at 320×240 (labels' direction error twice the studio's). Real tables carry printed
# cloths, mats, magazines, books and letters: dense, muted, non-repeating detail at every scale.


def _motif(rng: np.random.Generator, img: np.ndarray, cy: int, cx: int, r: int, ink: np.ndarray) -> None:
    """One printed motif at (cy, cx), radius ``r``: a dot, a leaf or a five-petalled flower."""
    size = img.shape[0]
    y0, y1 = max(0, cy - 2 * r), min(size, cy + 2 * r + 1)
    x0, x1 = max(0, cx - 2 * r), min(size, cx + 2 * r + 1)
    yy, xx = np.mgrid[y0:y1, x0:x1].astype(float)
    dy, dx = yy - cy, xx - cx
    kind = rng.integers(3)
    if kind == 0:  # a dot
        mask = dy * dy + dx * dx < r * r
    elif kind == 1:  # a leaf: a long ellipse at a random turn
        a = rng.uniform(0, np.pi)
        u, v = dx * np.cos(a) + dy * np.sin(a), -dx * np.sin(a) + dy * np.cos(a)
        mask = (u / (1.8 * r)) ** 2 + (v / (0.5 * r + 0.5)) ** 2 < 1
    else:  # a flower: five petals round a centre of another ink
        mask = np.zeros(dy.shape, bool)
        a0 = rng.uniform(0, 2 * np.pi)
        for k in range(5):
            a = a0 + 2 * np.pi * k / 5
            px, py = dx - 0.9 * r * np.cos(a), dy - 0.9 * r * np.sin(a)
            mask |= px * px + py * py < (0.55 * r) ** 2
        centre = dy * dy + dx * dx < (0.35 * r) ** 2
        img[y0:y1, x0:x1][centre] = 255 - ink
    img[y0:y1, x0:x1][mask] = ink


def printed_cloth(rng: np.random.Generator, size: int = 1024, motifs: int = 900) -> np.ndarray:
    """A printed tablecloth: the woven ground, and dots, leaves and flowers printed all over it in
    two or three muted inks, darker or lighter than the ground, at sizes over half a decade."""
    img = cloth(rng, size).astype(float)
    # each ink well apart from the ground in brightness: a dark one, or one mixed with white
    inks = [
        natural(rng) * rng.uniform(0.3, 0.5) if rng.random() < 0.6 else natural(rng) * 0.4 + 255 * 0.6 for _ in range(3)
    ]
    for _ in range(motifs):
        r = int(size * np.exp(rng.uniform(np.log(0.004), np.log(0.018)))) + 1
        cy, cx = rng.integers(0, size, 2)
        _motif(rng, img, int(cy), int(cx), r, inks[rng.integers(len(inks))])
    return np.clip(img, 0, 255).astype(np.uint8)


def magazine(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """An open magazine or a newspaper: a page of print with a large picture of its own."""
    img = paper(rng, size).astype(float)
    h, w = int(size * rng.uniform(0.35, 0.55)), int(size * rng.uniform(0.5, 0.8))
    y0, x0 = int(rng.integers(0, size - h)), int(rng.integers(0, size - w))
    if rng.random() < 0.5:
        picture = printed_cloth(rng, 128, motifs=60)
    else:  # a photograph in muted colours: no saturated shape that could pass for the task's objects
        n = fractal_noise(rng, 128, 5, 2)[..., None]
        picture = natural(rng) * (1 - n) * 1.2 + natural(rng) * n * 0.6
    ys, xs = np.linspace(0, 127, h).astype(int), np.linspace(0, 127, w).astype(int)
    img[y0 : y0 + h, x0 : x0 + w] = picture[np.ix_(ys, xs)] * 0.8 + natural(rng) * 0.2
    return np.clip(img, 0, 255).astype(np.uint8)


def book(rng: np.random.Generator, size: int = 160) -> np.ndarray:
    """A book or a box lying flat: a cover of one colour with a picture and a title."""
    img = np.tile(natural(rng) * rng.uniform(0.5, 1.0), (size, size, 1))
    m = size // 8
    inner = printed_cloth(rng, 96, motifs=25) if rng.random() < 0.5 else paper(rng, 96)
    ys = np.linspace(0, 95, size - 4 * m).astype(int)
    img[3 * m : size - m, m : size - m] = inner[np.ix_(ys, np.linspace(0, 95, size - 2 * m).astype(int))]
    img[m : 2 * m, m : size - m] = 255 - img[0, 0]  # the title's band
    for x in range(m + 2, size - m - 6, 9):
        img[m + m // 3 : 2 * m - m // 3, x : x + 6] = img[0, 0]
    return np.clip(img, 0, 255).astype(np.uint8)


def place_mat(rng: np.random.Generator, size: int = 192) -> np.ndarray:
    """A woven place mat: fine stripes of another cloth and a darker border."""
    img = cloth(rng, size).astype(float)
    b = max(2, size // 14)
    edge = natural(rng) * 0.5
    img[:b], img[-b:], img[:, :b], img[:, -b:] = edge, edge, edge, edge
    return np.clip(img, 0, 255).astype(np.uint8)


def worn_wood(rng: np.random.Generator, size: int = 1024) -> np.ndarray:
    """A used wooden table top seen close: planks whose grain shows as sharp dark lines that wander
    round knots, blotches of wear, and scratches."""
    img = wood(rng, size, planks=int(rng.integers(4, 9)), grain=rng.uniform(150, 260)).astype(float)
    yy, xx = np.mgrid[0:size, 0:size].astype(float)
    bend = fractal_noise(rng, size, 4, 3) * rng.uniform(25, 45)
    for _ in range(int(rng.integers(3, 8))):  # knots: the grain bends round them
        ky, kx, kr = rng.uniform(0, size), rng.uniform(0, size), size * rng.uniform(0.01, 0.03)
        d = np.hypot((yy - ky) / 0.6, xx - kx)
        bend += 6 * np.exp(-((d / (3 * kr)) ** 2)) * np.cos(d / kr * 2)
        img[d < kr] *= 0.55
    lines = np.sin(yy / size * rng.uniform(60, 120) + bend)
    img[lines > 0.9] *= 0.5  # the grain's dark lines
    img *= (0.8 + 0.4 * fractal_noise(rng, size, 4, 12))[..., None]  # wear
    for _ in range(int(rng.integers(20, 60))):  # scratches
        cy, cx, a = rng.uniform(0, size), rng.uniform(0, size), rng.uniform(0, np.pi)
        t = np.linspace(0, size * rng.uniform(0.02, 0.08), 64)
        ys, xs = (cy + t * np.sin(a)).astype(int), (cx + t * np.cos(a)).astype(int)
        ok = (ys >= 0) & (ys < size) & (xs >= 0) & (xs < size)
        img[ys[ok], xs[ok]] = img[ys[ok], xs[ok]] * 0.6 + 255 * 0.3
    return np.clip(img, 0, 255).astype(np.uint8)


def lived_in_table(rng: np.random.Generator, size: int = 1024) -> np.ndarray:
    """A table top in use: wood with the grain seen close, or a printed cloth, under magazines,
    letters, books and place mats (ten to eighteen of them)."""
    if rng.random() < 0.65:
        img = printed_cloth(rng, size)
    else:
        img = worn_wood(rng, size)
    things = (magazine, paper, book, place_mat)
    for _ in range(int(rng.integers(10, 19))):
        make = things[rng.integers(len(things))]
        side = int(size * rng.uniform(0.1, 0.2))
        cy, cx = rng.uniform(0.05, 0.95, 2) * size
        _paste(img, make(rng, side), cy, cx, rng.uniform(0, np.pi))
    return img
