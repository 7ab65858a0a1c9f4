"""Procedural surface materials: seeded, tileable albedo images with mip pyramids.

Each material is a square tile of albedo in [0, 1] laid on surfaces in world units (one texel
is ``sim.render.texel_m``), so both cameras see the same surface detail at the same place. The
tiles are periodic by construction (noise shaped in the Fourier domain, patterns whose periods
divide the tile), and each has a pyramid of 2x2-averaged levels: the renderer samples the level
that matches a pixel's footprint on the surface, which is what keeps far asphalt from aliasing
into false stereo matches.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from wearaid.sim.scenario import TEXTURES

Pyramid = tuple[NDArray[np.float32], ...]


def periodic_noise(
    rng: np.random.Generator, size: int, scale_px: float, aspect: float = 1.0
) -> NDArray[np.float32]:
    """Tileable Gaussian-correlated noise, zero mean, unit standard deviation.

    Parameters
    ----------
    size : side of the (size, size) tile
    scale_px : correlation length along rows (u), in texels
    aspect : correlation length along columns (v) divided by that along rows
    """
    white = rng.standard_normal((size, size))
    fu = np.fft.fftfreq(size)[None, :]
    fv = np.fft.fftfreq(size)[:, None]
    su, sv = scale_px, scale_px * aspect
    gain = np.exp(-2.0 * math.pi**2 * ((fu * su) ** 2 + (fv * sv) ** 2))
    out = np.real(np.fft.ifft2(np.fft.fft2(white) * gain))
    out -= out.mean()
    std = out.std()
    return (out / std if std > 0 else out).astype(np.float32)


def _cracks(rng: np.random.Generator, size: int, count: int) -> NDArray[np.float32]:
    """A mask of thin wandering cracks, drawn on a 3x3 mosaic and cut back to stay tileable."""
    canvas = np.zeros((3 * size, 3 * size), np.float32)
    for _ in range(count):
        x, y = rng.uniform(size, 2 * size, 2)
        angle = rng.uniform(0, 2 * math.pi)
        points = []
        for _ in range(int(rng.integers(6, 14))):
            points.append((x, y))
            angle += rng.normal(0, 0.5)
            step = rng.uniform(6, 18)
            x, y = x + step * math.cos(angle), y + step * math.sin(angle)
        pts = np.array(points, np.int32)
        for dx in (-size, 0, size):
            for dy in (-size, 0, size):
                shifted = np.add(pts, np.array([dx, dy], np.int32))
                cv2.polylines(canvas, [shifted], False, 1.0, 1, cv2.LINE_AA)
    return canvas[size : 2 * size, size : 2 * size]


def _bricks(
    rng: np.random.Generator, size: int, brick_u: int, brick_v: int, mortar: int
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Per-texel brick shade (one value per brick) and a mortar mask for running bond."""
    v, u = np.mgrid[0:size, 0:size]
    row = v // brick_v
    shifted = (u + (row % 2) * (brick_u // 2)) % size
    col = shifted // brick_u
    n_rows, n_cols = size // brick_v, size // brick_u
    shade = rng.normal(0.0, 1.0, (n_rows, n_cols)).astype(np.float32)
    per_texel = shade[row % n_rows, col % n_cols]
    joint = ((v % brick_v) < mortar) | ((shifted % brick_u) < mortar)
    return per_texel, joint.astype(np.float32)


def _material(name: str, rng: np.random.Generator, size: int) -> NDArray[np.float32]:
    """One material's albedo tile (size, size) float32 in [0, 1]."""

    def noise(scale: float, aspect: float = 1.0) -> NDArray[np.float32]:
        return periodic_noise(rng, size, scale, aspect)

    if name == "asphalt":
        specks = (noise(0.7) > 2.2).astype(np.float32)
        tile = 0.21 + 0.025 * noise(0.8) + 0.02 * noise(25.0) + 0.08 * specks
    elif name == "concrete":
        cracks = _cracks(rng, size, 6)
        stains = np.clip(noise(60.0), 0.0, None)
        v, u = np.mgrid[0:size, 0:size]
        joints = ((u % (size // 3)) < 2) | ((v % (size // 3)) < 2)
        tile = 0.55 + 0.03 * noise(0.8) + 0.04 * noise(12.0) - 0.08 * stains
        tile = tile - 0.22 * cracks - 0.15 * joints
    elif name == "brick":
        shade, joint = _bricks(rng, size, 32, 8, 1)
        tile = 0.36 + 0.05 * shade + 0.03 * noise(0.8)
        tile = np.where(joint > 0, 0.58 + 0.02 * noise(0.8), tile)
    elif name == "grass":
        blades = noise(0.6, 3.0)
        tile = 0.27 + 0.09 * blades + 0.05 * noise(5.0) + 0.04 * noise(40.0)
    elif name == "wood":
        grain = noise(40.0, 0.04)
        v, _ = np.mgrid[0:size, 0:size]
        planks = (v % (size // 32)) < 1
        tile = 0.43 + 0.07 * grain + 0.02 * noise(0.8) - 0.15 * planks
    elif name == "tiles":
        shade, joint = _bricks(rng, size, 32, 32, 2)
        tile = 0.6 + 0.04 * shade + 0.015 * noise(0.8) + 0.03 * noise(20.0)
        tile = np.where(joint > 0, 0.35, tile)
    elif name == "metal":
        tile = 0.45 + 0.03 * noise(30.0, 0.05) + 0.01 * noise(0.8)
    elif name == "plaster":
        tile = 0.68 + 0.012 * noise(0.8) + 0.03 * noise(30.0)
    elif name == "paint":
        worn = np.clip(noise(6.0) - 1.2, 0.0, None)
        tile = 0.78 + 0.015 * noise(0.8) - 0.25 * worn
    else:  # pragma: no cover - TEXTURES and this table are kept together
        raise ValueError(f"texture: expected one of {', '.join(TEXTURES)}, got {name!r}")
    return np.asarray(np.clip(tile, 0.02, 0.98), dtype=np.float32)


def build_pyramid(tile: NDArray[np.float32], min_size: int = 4) -> Pyramid:
    """2x2-averaged levels of a tile, finest first, down to ``min_size`` texels."""
    levels = [tile]
    while levels[-1].shape[0] > min_size:
        prev = levels[-1]
        half = 0.25 * (prev[0::2, 0::2] + prev[1::2, 0::2] + prev[0::2, 1::2] + prev[1::2, 1::2])
        levels.append(half.astype(np.float32))
    return tuple(levels)


@lru_cache(maxsize=64)
def material_pyramid(material: int, seed: int, size: int) -> Pyramid:
    """The mip pyramid of material ``TEXTURES[material]`` for this seed (cached)."""
    rng = np.random.default_rng([seed, material, 7001])
    return build_pyramid(_material(TEXTURES[material], rng, size))


@lru_cache(maxsize=8)
def macro_tile(seed: int, size: int = 256) -> NDArray[np.float32]:
    """Large-scale brightness variation (multiplier around 1) that hides the tiles' period."""
    rng = np.random.default_rng([seed, 7002])
    return (1.0 + 0.08 * periodic_noise(rng, size, 6.0)).astype(np.float32)


@lru_cache(maxsize=8)
def leaves_pyramid(seed: int, size: int = 256) -> Pyramid:
    """Occlusion of sunlight by a tree crown's leaves, in [0, 1], with its pyramid."""
    rng = np.random.default_rng([seed, 7003])
    blobs = periodic_noise(rng, size, 3.0) + 0.5 * periodic_noise(rng, size, 12.0)
    return build_pyramid(np.clip(0.5 + 1.5 * blobs, 0.0, 1.0).astype(np.float32))


#: cv2.remap's maps must stay below 32767 columns: samples are laid out in rows of this width.
_REMAP_ROW = 1024


def sample_bilinear(
    image: NDArray[np.float32], u_px: NDArray[np.float32], v_px: NDArray[np.float32]
) -> NDArray[np.float32]:
    """Bilinear samples of a periodic image at texel coordinates (u along columns).

    Parameters
    ----------
    image : (S, S) float32 tile
    u_px, v_px : (N,) float32 coordinates in texels (any range; the tile repeats)

    Returns
    -------
    (N,) float32
    """
    n = u_px.shape[0]
    if n == 0:
        return np.empty(0, np.float32)
    size_v, size_u = image.shape
    rows = -(-n // _REMAP_ROW)
    mx = np.zeros(rows * _REMAP_ROW, np.float32)
    my = np.zeros(rows * _REMAP_ROW, np.float32)
    mx[:n] = np.mod(u_px, size_u)
    my[:n] = np.mod(v_px, size_v)
    out = cv2.remap(
        image,
        mx.reshape(rows, _REMAP_ROW),
        my.reshape(rows, _REMAP_ROW),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_WRAP,
    )
    return np.asarray(out, dtype=np.float32).reshape(-1)[:n]


def sample_trilinear(
    pyramid: Pyramid,
    u_m: NDArray[np.float32],
    v_m: NDArray[np.float32],
    level: NDArray[np.float32],
    texel_m: float,
) -> NDArray[np.float32]:
    """Samples of a pyramid at surface coordinates, blending the two levels around ``level``.

    Parameters
    ----------
    u_m, v_m : (N,) float32 surface coordinates, metres
    level : (N,) float32 fractional pyramid level (0 finest), e.g. log2(footprint / texel)
    texel_m : texel size of level 0
    """
    out = np.zeros(u_m.shape, np.float32)
    top = len(pyramid) - 1
    level = np.clip(level, 0.0, float(top))
    lo = np.floor(level).astype(np.int32)
    frac = level - lo
    for lev in range(int(lo.min(initial=top)), int(min(top, lo.max(initial=0) + 1)) + 1):
        w = np.where(lo == lev, 1.0 - frac, 0.0) + np.where(lo + 1 == lev, frac, 0.0)
        sel = np.flatnonzero(w > 0)
        if sel.size == 0:
            continue
        scale = np.float32(1.0 / (texel_m * 2.0**lev))
        values = sample_bilinear(pyramid[lev], u_m[sel] * scale, v_m[sel] * scale)
        out[sel] += w[sel].astype(np.float32) * values
    return out


@dataclass(frozen=True)
class TextureAtlas:
    """Every material's pyramid packed in one image, so a frame samples all surfaces at once.

    Each level of each material is stored with one extra wrapped row and column, so bilinear
    samples at coordinates reduced modulo the level's size never read across blocks.

    Attributes
    ----------
    image : (H, W) float32 albedo
    offsets : (materials, levels, 2) float32 [column, row] of each block's first texel
    sizes : (levels,) float32 side of each level's tile, texels
    inv_texel : (levels,) float32 texels per metre at each level
    """

    image: NDArray[np.float32]
    offsets: NDArray[np.float32]
    sizes: NDArray[np.float32]
    inv_texel: NDArray[np.float32]

    @property
    def levels(self) -> int:
        """Number of pyramid levels."""
        return int(self.sizes.shape[0])

    def sample(
        self,
        material: NDArray[np.int32],
        u_m: NDArray[np.float32],
        v_m: NDArray[np.float32],
        level: NDArray[np.float32],
    ) -> NDArray[np.float32]:
        """Trilinear albedo samples, (N,) float32.

        Parameters
        ----------
        material : (N,) index into TEXTURES
        u_m, v_m : (N,) surface coordinates, metres
        level : (N,) fractional pyramid level, log2(pixel footprint / texel)
        """
        top = self.levels - 1
        level = np.clip(level, 0.0, np.float32(top))
        lo = level.astype(np.int32)
        frac = level - lo
        # every level tiles the same span of surface: wrap once, in metres
        tile_m = np.float32(self.sizes[0] / self.inv_texel[0])
        u_w = u_m - tile_m * np.floor(u_m * (1.0 / tile_m))
        v_w = v_m - tile_m * np.floor(v_m * (1.0 / tile_m))
        first = material * self.levels
        out = np.zeros(u_m.shape, np.float32)
        for lev, weight in ((lo, 1.0 - frac), (np.minimum(lo + 1, top), frac)):
            scale = self.inv_texel[lev]
            block = first + lev
            x = u_w * scale + self.offsets_x[block]
            y = v_w * scale + self.offsets_y[block]
            out += weight * _remap_flat(self.image, x, y)
        return out

    @property
    def offsets_x(self) -> NDArray[np.float32]:
        """Column offsets of the blocks, flat by material * levels + level."""
        return self._flat_offsets[0]

    @property
    def offsets_y(self) -> NDArray[np.float32]:
        """Row offsets of the blocks, flat by material * levels + level."""
        return self._flat_offsets[1]

    @cached_property
    def _flat_offsets(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        flat = self.offsets.reshape(-1, 2)
        return np.ascontiguousarray(flat[:, 0]), np.ascontiguousarray(flat[:, 1])


def _remap_flat(
    image: NDArray[np.float32], x: NDArray[np.float32], y: NDArray[np.float32]
) -> NDArray[np.float32]:
    n = x.shape[0]
    if n == 0:
        return np.empty(0, np.float32)
    rows = -(-n // _REMAP_ROW)
    mx = np.zeros(rows * _REMAP_ROW, np.float32)
    my = np.zeros(rows * _REMAP_ROW, np.float32)
    mx[:n], my[:n] = x, y
    out = cv2.remap(
        image,
        mx.reshape(rows, _REMAP_ROW),
        my.reshape(rows, _REMAP_ROW),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return np.asarray(out, dtype=np.float32).reshape(-1)[:n]


@lru_cache(maxsize=8)
def texture_atlas(seed: int, size: int, texel_m: float) -> TextureAtlas:
    """The atlas of every material for this seed (cached)."""
    pyramids = [material_pyramid(m, seed, size) for m in range(len(TEXTURES))]
    levels = len(pyramids[0])
    width = sum(p.shape[0] + 1 for p in pyramids[0])
    image = np.zeros((len(pyramids) * (size + 1), width), np.float32)
    offsets = np.zeros((len(pyramids), levels, 2), np.float32)
    for m, pyramid in enumerate(pyramids):
        col, row = 0, m * (size + 1)
        for lev, tile in enumerate(pyramid):
            n = tile.shape[0]
            wrapped = np.pad(tile, ((0, 1), (0, 1)), mode="wrap")
            image[row : row + n + 1, col : col + n + 1] = wrapped
            offsets[m, lev] = (col, row)
            col += n + 1
    sizes = np.array([p.shape[0] for p in pyramids[0]], np.float32)
    inv_texel = np.array([1.0 / (texel_m * 2.0**lev) for lev in range(levels)], np.float32)
    return TextureAtlas(image=image, offsets=offsets, sizes=sizes, inv_texel=inv_texel)
