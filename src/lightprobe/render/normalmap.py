"""Normal maps: a tangent-space image, or procedural bumps.

A tangent-space normal ``(x, y, z)`` is stored as ``c = (n + 1)/2`` in the
OpenGL convention (green is up: +y points toward decreasing image row, i.e.
decreasing v here, since v runs down with the rows).  With the surface frame
``T`` (the tangent orthogonalised against ``N``) and ``B = w (N × T)`` (the
direction of increasing v), the perturbed normal is
``normalize(x T − y B + z N)``.

``bumps``: the height field ``h(u, v) = a sin(2π f u) sin(2π f v)`` with
``a = s / (2π f)`` (``s`` the steepest slope), whose tangent-space normal is
``normalize(−∂h/∂u, ∂h/∂v, 1)`` in the convention above (``−∂h/∂v`` along +v
is ``+∂h/∂v`` along the stored +y).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import LightprobeError
from ..io.images import read_image
from ..tonemap import linear_to_srgb

_LDR = ("png", "jpeg", "tiff")


@dataclass(frozen=True, eq=False)
class NormalMap:
    """A tangent-space normal map ``image (H, W, 3)`` in [−1, 1], or procedural
    bumps (``image`` None) of ``frequency`` cycles per uv unit and ``slope``."""

    image: np.ndarray | None = None
    frequency: float = 8.0
    slope: float = 0.6
    repeat: float = 1.0

    def tangent_normals(self, uv: np.ndarray) -> np.ndarray:
        """Tangent-space unit normals ``(P, 3)`` at ``uv (P, 2)``."""
        u, v = uv[:, 0] * self.repeat, uv[:, 1] * self.repeat
        if self.image is None:
            k = 2 * np.pi * self.frequency
            a = self.slope / k
            hu = a * k * np.cos(k * u) * np.sin(k * v)
            hv = a * k * np.sin(k * u) * np.cos(k * v)
            n = np.stack([-hu, hv, np.ones_like(u)], 1)
        else:
            n = _bilinear_wrap(self.image, u, v)
        return n / np.linalg.norm(n, axis=1, keepdims=True)


def _bilinear_wrap(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    x, y = u * w - 0.5, v * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    x0, y0 = x0.astype(np.int64) % w, y0.astype(np.int64) % h
    x1, y1 = (x0 + 1) % w, (y0 + 1) % h
    return (1 - fy) * ((1 - fx) * img[y0, x0] + fx * img[y0, x1]) + fy * (
        (1 - fx) * img[y1, x0] + fx * img[y1, x1]
    )


def load_normal_map(path: str, repeat: float = 1.0) -> NormalMap:
    """Read a tangent-space normal map image (8/16-bit values as stored, or float)."""
    img = read_image(path)
    px = img.pixels
    if px.shape[2] < 3:
        raise LightprobeError(f"{path}: a normal map needs three channels, got {px.shape[2]}")
    c = px[..., :3].astype(np.float64)
    if img.format in _LDR:
        c = linear_to_srgb(c.astype(np.float32)).astype(np.float64)  # undo the sRGB decode
    n = 2 * c - 1
    length = np.linalg.norm(n, axis=-1)
    if not np.all(np.isfinite(n)) or np.any(length < 1e-3):
        raise LightprobeError(f"{path}: not a normal map (texels of zero length or not finite)")
    median = float(np.median(length))
    if not 0.7 <= median <= 1.3:
        raise LightprobeError(
            f"{path}: not a normal map (median texel length {median:.3f}, expected about 1)"
        )
    return NormalMap(n, repeat=float(repeat))


def get_normal_map(spec: str | None, repeat: float = 1.0) -> NormalMap | None:
    """``None``, ``bumps`` (optionally ``bumps:FREQ`` or ``bumps:FREQ:SLOPE``) or an image path."""
    if not spec:
        return None
    name, _, rest = str(spec).partition(":")
    if name == "bumps":
        try:
            vals = [float(v) for v in rest.split(":") if v]
        except ValueError:
            vals = [float("nan")]
        if len(vals) > 2 or not all(np.isfinite(vals)) or any(v <= 0 for v in vals):
            raise LightprobeError(f"bumps takes bumps[:FREQUENCY[:SLOPE]] > 0, got {spec!r}")
        return NormalMap(None, *vals, repeat=float(repeat))
    return load_normal_map(spec, repeat)


def perturb(nm: NormalMap, normal: np.ndarray, tangent: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Normals ``(P, 3)`` bent by the map in each point's ``(T, B, N)`` frame."""
    ts = nm.tangent_normals(uv)
    t = tangent[:, :3] - normal * np.sum(normal * tangent[:, :3], axis=1, keepdims=True)
    length = np.linalg.norm(t, axis=1, keepdims=True)
    helper = np.where(np.abs(normal[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    t = np.where(length > 1e-9, t / np.maximum(length, 1e-300), np.cross(normal, helper))
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    b = tangent[:, 3:] * np.cross(normal, t)
    n = ts[:, :1] * t - ts[:, 1:2] * b + ts[:, 2:] * normal
    return n / np.linalg.norm(n, axis=1, keepdims=True)
