"""GPU pixel formats: encoding float32 texels to the bytes engines upload.

One registry, :data:`FORMATS`, names each format once with its identifiers in
every container (Vulkan ``VkFormat`` for KTX2, ``DXGI_FORMAT`` for DDS, the
OpenGL internal format / format / type for KTX1) and its encoder and decoder.

Packed floats follow the OpenGL 4.6 / Vulkan rules (*Khronos, "Vulkan
Specification", §"Unsigned 11-Bit / 10-Bit Floating-Point Numbers"*, and
*EXT_texture_shared_exponent*): round to nearest, negative values become 0,
finite values above the largest representable become the largest.  Values a
format cannot hold are clamped with a :class:`LightprobeWarning` that counts
them; NaN and Inf are refused.

Worst round-trip error (measured over all exponents in the tests):

=========== ==========================================================
rgba32f      exact
rgba16f      relative 2⁻¹¹ (4.9e-4) for |x| ≥ 2⁻¹⁴; absolute 2⁻²⁵ below
rg11b10f     relative 2⁻⁷ (0.78 %) on R, G; 2⁻⁶ (1.6 %) on B; absolute
             2⁻²¹ / 2⁻²⁰ below 2⁻¹⁴
rgb9e5       absolute 2⁻⁹ (0.2 %) of the texel's largest component, at least 2⁻²⁵
rgba8srgb    half a step of the sRGB-encoded value (LDR: clamped to [0, 1])
=========== ==========================================================
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import LightprobeError, LightprobeWarning
from ..tonemap import linear_to_srgb, srgb_to_linear

HALF_MAX = 65504.0
UF11_MAX = 65024.0
UF10_MAX = 64512.0
RGB9E5_MAX = 511.0 / 512.0 * 2.0**16  # 65408


@dataclass(frozen=True)
class PixelFormat:
    """A texel format and its name in each container."""

    name: str
    channels: int
    texel_bytes: int
    type_size: int
    vk: int
    dxgi: int
    gl: tuple[int, int, int]  # internal format, format, type
    encode: Callable[[np.ndarray], np.ndarray]
    decode: Callable[[np.ndarray], np.ndarray]
    doc: str


def _clamp(x: np.ndarray, lo: float, hi, fmt: str, what: str) -> np.ndarray:
    """Refuse NaN/Inf; clamp to [lo, hi] (hi may be per channel), counting what moved."""
    if not np.all(np.isfinite(x)):
        bad = int(np.count_nonzero(~np.isfinite(x)))
        raise LightprobeError(f"{what}: {bad} NaN/Inf values cannot be stored as {fmt}")
    low, high = int(np.count_nonzero(x < lo)), int(np.count_nonzero(x > hi))
    if low or high:
        parts = []
        if low:
            parts.append(f"{low} below {lo:g}")
        if high:
            parts.append(f"{high} above {np.max(hi):g}")
        warnings.warn(
            f"{what}: {' and '.join(parts)} clamped to fit {fmt}", LightprobeWarning, stacklevel=4
        )
        x = np.clip(x, lo, hi)
    return x


def _rgba(x: np.ndarray, alpha: float = 1.0) -> np.ndarray:
    """(..., C) to (..., 4): grey replicated, missing alpha = ``alpha``."""
    c = x.shape[-1]
    if c == 4:
        return x
    a = x[..., 1:2] if c == 2 else np.full(x.shape[:-1] + (1,), alpha, x.dtype)
    return np.concatenate([rgb_channels(x), a], axis=-1)


def rgb_channels(x: np.ndarray) -> np.ndarray:
    """(..., C) to (..., 3): grey (1 channel, or grey and alpha) spread to RGB,
    alpha dropped."""
    return np.repeat(x[..., :1], 3, -1) if x.shape[-1] < 3 else x[..., :3]


def _rg(x: np.ndarray) -> np.ndarray:
    if x.shape[-1] != 2:
        raise LightprobeError(f"two-channel formats need 2 channels, got {x.shape[-1]}")
    return x


def _bytes(words: np.ndarray) -> np.ndarray:
    """Little-endian bytes of an array, as (..., nbytes) uint8."""
    w = np.ascontiguousarray(words.astype(words.dtype.newbyteorder("<"), copy=False))
    return w.view(np.uint8).reshape(w.shape[:-1] + (-1,))


def _words(data: np.ndarray, dtype: str, n: int) -> np.ndarray:
    return (
        np.ascontiguousarray(data)
        .view(np.dtype(dtype).newbyteorder("<"))
        .reshape(data.shape[:-1] + (n,))
    )


def _float_codec(name: str, dtype: str, channels: int, shape, limit: float | None):
    def encode(x: np.ndarray, what: str = "texels") -> np.ndarray:
        x = shape(np.asarray(x, np.float32))
        if limit is not None:
            x = _clamp(x, -limit, limit, name, what)
        elif not np.all(np.isfinite(x)):
            raise LightprobeError(f"{what}: NaN/Inf values cannot be stored")
        return _bytes(x.astype(dtype))

    def decode(b: np.ndarray) -> np.ndarray:
        return _words(b, dtype, channels).astype(np.float32)

    return encode, decode


def _small_float(v: np.ndarray, mbits: int) -> np.ndarray:
    """Unsigned 5-bit-exponent float codes (bias 15) of ``v`` in [0, max], round to nearest even."""
    v = np.asarray(v, np.float32)
    b = v.view(np.uint32).astype(np.int64)
    shift = 23 - mbits
    bn = b - ((127 - 15) << 23)
    bn = bn + ((1 << (shift - 1)) - 1) + ((bn >> shift) & 1)
    normal = (bn >> shift).astype(np.int64)
    sub = np.rint(v.astype(np.float64) * 2.0 ** (14 + mbits)).astype(np.int64)
    return np.where(v >= 2.0**-14, normal, sub).astype(np.uint32)


def _small_float_value(code: np.ndarray, mbits: int) -> np.ndarray:
    e = (code >> mbits).astype(np.int64)
    m = (code & ((1 << mbits) - 1)).astype(np.float64)
    value = np.where(e == 0, m * 2.0 ** (-14 - mbits), (1 + m / (1 << mbits)) * 2.0 ** (e - 15))
    value = np.where(e == 31, np.where(m == 0, np.inf, np.nan), value)
    return value.astype(np.float32)


def encode_rg11b10(x: np.ndarray, what: str = "texels") -> np.ndarray:
    """(..., C) float to (..., 4) bytes of B10G11R11_UFLOAT_PACK32 (R in bits 0-10)."""
    x = rgb_channels(np.asarray(x, np.float32))
    x = _clamp(x, 0.0, np.array([UF11_MAX, UF11_MAX, UF10_MAX], np.float32), "rg11b10f", what)
    r, g, b = _small_float(x[..., 0], 6), _small_float(x[..., 1], 6), _small_float(x[..., 2], 5)
    return _bytes((r | (g << 11) | (b << 22)).astype(np.uint32)[..., None])


def decode_rg11b10(data: np.ndarray) -> np.ndarray:
    w = _words(data, "u4", 1)[..., 0]
    return np.stack(
        [
            _small_float_value(w & 0x7FF, 6),
            _small_float_value((w >> 11) & 0x7FF, 6),
            _small_float_value((w >> 22) & 0x3FF, 5),
        ],
        axis=-1,
    )


def encode_rgb9e5(x: np.ndarray, what: str = "texels") -> np.ndarray:
    """(..., C) float to (..., 4) bytes of E5B9G9R9_UFLOAT_PACK32 (EXT_texture_shared_exponent)."""
    rgb = rgb_channels(np.asarray(x, np.float32))
    c = _clamp(rgb, 0.0, RGB9E5_MAX, "rgb9e5", what).astype(np.float64)
    maxc = c.max(axis=-1)
    _, e2 = np.frexp(maxc)  # maxc = f 2^e2, f in [0.5, 1): floor(log2 maxc) = e2 - 1
    exp = np.where(maxc > 0, np.maximum(-16, e2 - 1), -16) + 1 + 15
    maxs = np.floor(maxc / np.exp2(exp - 24) + 0.5)
    exp = np.where(maxs == 512, exp + 1, exp)
    s = np.floor(c / np.exp2(exp - 24)[..., None] + 0.5).astype(np.uint32)
    word = s[..., 0] | (s[..., 1] << 9) | (s[..., 2] << 18) | (exp.astype(np.uint32) << 27)
    return _bytes(word.astype(np.uint32)[..., None])


def decode_rgb9e5(data: np.ndarray) -> np.ndarray:
    w = _words(data, "u4", 1)[..., 0]
    scale = np.exp2((w >> 27).astype(np.float64) - 24)
    m = np.stack([w & 0x1FF, (w >> 9) & 0x1FF, (w >> 18) & 0x1FF], axis=-1)
    return (m * scale[..., None]).astype(np.float32)


def encode_rgba8_srgb(x: np.ndarray, what: str = "texels") -> np.ndarray:
    x = _rgba(np.asarray(x, np.float32))
    x = _clamp(x, 0.0, 1.0, "rgba8srgb", what)
    rgb = linear_to_srgb(x[..., :3])
    out = np.concatenate([rgb, x[..., 3:]], axis=-1)
    return np.floor(np.clip(out, 0, 1) * 255 + 0.5).astype(np.uint8)


def decode_rgba8_srgb(data: np.ndarray) -> np.ndarray:
    x = data.astype(np.float32) / 255
    return np.concatenate([srgb_to_linear(x[..., :3]), x[..., 3:]], axis=-1).astype(np.float32)


_GL_RGBA, _GL_RGB, _GL_RG = 0x1908, 0x1907, 0x8227
_GL_HALF, _GL_FLOAT, _GL_UBYTE = 0x140B, 0x1406, 0x1401


def _make() -> dict[str, PixelFormat]:
    h4 = _float_codec("rgba16f", "<f2", 4, _rgba, HALF_MAX)
    f4 = _float_codec("rgba32f", "<f4", 4, _rgba, None)
    h2 = _float_codec("rg16f", "<f2", 2, _rg, HALF_MAX)
    f2 = _float_codec("rg32f", "<f4", 2, _rg, None)
    return {
        "rgba16f": PixelFormat(
            "rgba16f", 4, 8, 2, 97, 10, (0x881A, _GL_RGBA, _GL_HALF), *h4, "half float RGBA"
        ),
        "rgba32f": PixelFormat(
            "rgba32f", 4, 16, 4, 109, 2, (0x8814, _GL_RGBA, _GL_FLOAT), *f4, "float RGBA"
        ),
        "rg11b10f": PixelFormat(
            "rg11b10f",
            3,
            4,
            4,
            122,
            26,
            (0x8C3A, _GL_RGB, 0x8C3B),
            encode_rg11b10,
            decode_rg11b10,
            "packed unsigned 11/11/10-bit floats",
        ),
        "rgb9e5": PixelFormat(
            "rgb9e5",
            3,
            4,
            4,
            123,
            67,
            (0x8C3D, _GL_RGB, 0x8C3E),
            encode_rgb9e5,
            decode_rgb9e5,
            "9-bit mantissas with a shared 5-bit exponent",
        ),
        "rgba8srgb": PixelFormat(
            "rgba8srgb",
            4,
            4,
            1,
            43,
            29,
            (0x8C43, _GL_RGBA, _GL_UBYTE),
            encode_rgba8_srgb,
            decode_rgba8_srgb,
            "8-bit sRGB RGBA (LDR)",
        ),
        "rg16f": PixelFormat(
            "rg16f", 2, 4, 2, 83, 34, (0x822F, _GL_RG, _GL_HALF), *h2, "half float RG (LUTs)"
        ),
        "rg32f": PixelFormat(
            "rg32f", 2, 8, 4, 103, 16, (0x8230, _GL_RG, _GL_FLOAT), *f2, "float RG (LUTs)"
        ),
    }


#: Every format the containers read and write, by name.
FORMATS: dict[str, PixelFormat] = _make()


def get_format(name: str) -> PixelFormat:
    """Look a format up by name (case-insensitive), with a clear error."""
    try:
        return FORMATS[name.lower()]
    except (KeyError, AttributeError):
        raise LightprobeError(
            f"unknown pixel format {name!r}; known: {', '.join(FORMATS)}"
        ) from None


def find_format(key: str, value: int) -> PixelFormat | None:
    """The format whose ``key`` (``vk``, ``dxgi``) equals ``value``."""
    return next((f for f in FORMATS.values() if getattr(f, key) == value), None)


__all__ = ["FORMATS", "HALF_MAX", "RGB9E5_MAX", "PixelFormat", "find_format", "get_format"]
