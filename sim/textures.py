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


def wood(rng: np.random.Generator, size: int = 512) -> np.ndarray:
    """Planks with grain: a floor."""
    base = np.array([rng.uniform(90, 170), rng.uniform(60, 110), rng.uniform(30, 70)])
    yy, xx = np.mgrid[0:size, 0:size].astype(float)
    planks = 6
    plank = (yy * planks // size).astype(int)
    offs = rng.random(planks + 1)[plank] * size
    grain = np.sin((xx + offs) / size * 40 + fractal_noise(rng, size, 4, 2) * 12)
    shade = 0.8 + 0.25 * rng.random(planks + 1)[plank]
    img = base * (shade + 0.12 * grain)[..., None]
    img[(yy % (size // planks)) < 2] *= 0.4
    img += (fractal_noise(rng, size, 3, 32)[..., None] - 0.5) * 40
    return np.clip(img, 0, 255).astype(np.uint8)


def flat(colour: np.ndarray, size: int = 8) -> np.ndarray:
    return np.tile(np.asarray(colour, dtype=np.uint8), (size, size, 1))
