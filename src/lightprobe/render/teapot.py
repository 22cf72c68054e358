"""The Utah teapot: Newell's bicubic Bézier patches, tessellated.

Martin Newell's 1975 teapot (public domain) in the compact form of ten
patches and 127 control points: the rim, body, lid and bottom patches
describe one quadrant and are mirrored in x and y, the handle and spout
are mirrored in y only (32 patches in all).  The data's +z is up; here it is
turned to +Y up with the spout toward +X, centred on its bounding box and
scaled by 1/3 (height 1.05, spout tip to handle 2.1).

A patch ``P(s, t) = Σ_ij B_i(s) B_j(t) P_ij`` with cubic Bernstein ``B`` is
sampled on a ``(level + 1)²`` grid; coincident vertices along patch seams
are welded, triangles collapsed at the lid's and bottom's centres dropped,
and normals are area-weighted over the welded mesh.
"""

from __future__ import annotations

import numpy as np

from ..errors import LightprobeError
from .mesh import Mesh, smooth_normals

#: Control points (x, y, z), z up.
POINTS = np.array(
    [
        (0.2, 0, 2.7),
        (0.2, -0.112, 2.7),
        (0.112, -0.2, 2.7),
        (0, -0.2, 2.7),
        (1.3375, 0, 2.53125),
        (1.3375, -0.749, 2.53125),
        (0.749, -1.3375, 2.53125),
        (0, -1.3375, 2.53125),
        (1.4375, 0, 2.53125),
        (1.4375, -0.805, 2.53125),
        (0.805, -1.4375, 2.53125),
        (0, -1.4375, 2.53125),
        (1.5, 0, 2.4),
        (1.5, -0.84, 2.4),
        (0.84, -1.5, 2.4),
        (0, -1.5, 2.4),
        (1.75, 0, 1.875),
        (1.75, -0.98, 1.875),
        (0.98, -1.75, 1.875),
        (0, -1.75, 1.875),
        (2, 0, 1.35),
        (2, -1.12, 1.35),
        (1.12, -2, 1.35),
        (0, -2, 1.35),
        (2, 0, 0.9),
        (2, -1.12, 0.9),
        (1.12, -2, 0.9),
        (0, -2, 0.9),
        (-2, 0, 0.9),
        (2, 0, 0.45),
        (2, -1.12, 0.45),
        (1.12, -2, 0.45),
        (0, -2, 0.45),
        (1.5, 0, 0.225),
        (1.5, -0.84, 0.225),
        (0.84, -1.5, 0.225),
        (0, -1.5, 0.225),
        (1.5, 0, 0.15),
        (1.5, -0.84, 0.15),
        (0.84, -1.5, 0.15),
        (0, -1.5, 0.15),
        (-1.6, 0, 2.025),
        (-1.6, -0.3, 2.025),
        (-1.5, -0.3, 2.25),
        (-1.5, 0, 2.25),
        (-2.3, 0, 2.025),
        (-2.3, -0.3, 2.025),
        (-2.5, -0.3, 2.25),
        (-2.5, 0, 2.25),
        (-2.7, 0, 2.025),
        (-2.7, -0.3, 2.025),
        (-3, -0.3, 2.25),
        (-3, 0, 2.25),
        (-2.7, 0, 1.8),
        (-2.7, -0.3, 1.8),
        (-3, -0.3, 1.8),
        (-3, 0, 1.8),
        (-2.7, 0, 1.575),
        (-2.7, -0.3, 1.575),
        (-3, -0.3, 1.35),
        (-3, 0, 1.35),
        (-2.5, 0, 1.125),
        (-2.5, -0.3, 1.125),
        (-2.65, -0.3, 0.9375),
        (-2.65, 0, 0.9375),
        (-2, -0.3, 0.9),
        (-1.9, -0.3, 0.6),
        (-1.9, 0, 0.6),
        (1.7, 0, 1.425),
        (1.7, -0.66, 1.425),
        (1.7, -0.66, 0.6),
        (1.7, 0, 0.6),
        (2.6, 0, 1.425),
        (2.6, -0.66, 1.425),
        (3.1, -0.66, 0.825),
        (3.1, 0, 0.825),
        (2.3, 0, 2.1),
        (2.3, -0.25, 2.1),
        (2.4, -0.25, 2.025),
        (2.4, 0, 2.025),
        (2.7, 0, 2.4),
        (2.7, -0.25, 2.4),
        (3.3, -0.25, 2.4),
        (3.3, 0, 2.4),
        (2.8, 0, 2.475),
        (2.8, -0.25, 2.475),
        (3.525, -0.25, 2.49375),
        (3.525, 0, 2.49375),
        (2.9, 0, 2.475),
        (2.9, -0.15, 2.475),
        (3.45, -0.15, 2.5125),
        (3.45, 0, 2.5125),
        (2.8, 0, 2.4),
        (2.8, -0.15, 2.4),
        (3.2, -0.15, 2.4),
        (3.2, 0, 2.4),
        (0, 0, 3.15),
        (0.8, 0, 3.15),
        (0.8, -0.45, 3.15),
        (0.45, -0.8, 3.15),
        (0, -0.8, 3.15),
        (0, 0, 2.85),
        (1.4, 0, 2.4),
        (1.4, -0.784, 2.4),
        (0.784, -1.4, 2.4),
        (0, -1.4, 2.4),
        (0.4, 0, 2.55),
        (0.4, -0.224, 2.55),
        (0.224, -0.4, 2.55),
        (0, -0.4, 2.55),
        (1.3, 0, 2.55),
        (1.3, -0.728, 2.55),
        (0.728, -1.3, 2.55),
        (0, -1.3, 2.55),
        (1.3, 0, 2.4),
        (1.3, -0.728, 2.4),
        (0.728, -1.3, 2.4),
        (0, -1.3, 2.4),
        (0, 0, 0),
        (1.425, -0.798, 0),
        (1.5, 0, 0.075),
        (1.425, 0, 0),
        (0.798, -1.425, 0),
        (0, -1.5, 0.075),
        (0, -1.425, 0),
        (1.5, -0.84, 0.075),
        (0.84, -1.5, 0.075),
    ]
)

#: Sixteen control-point indices per patch, rows of four along s.
PATCHES = np.array(
    [
        [102, 103, 104, 105, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15],  # rim
        [12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27],  # body
        [24, 25, 26, 27, 29, 30, 31, 32, 33, 34, 35, 36, 37, 38, 39, 40],
        [96, 96, 96, 96, 97, 98, 99, 100, 101, 101, 101, 101, 0, 1, 2, 3],  # lid
        [0, 1, 2, 3, 106, 107, 108, 109, 110, 111, 112, 113, 114, 115, 116, 117],
        [118, 118, 118, 118, 124, 122, 119, 121, 123, 126, 125, 120, 40, 39, 38, 37],  # bottom
        [41, 42, 43, 44, 45, 46, 47, 48, 49, 50, 51, 52, 53, 54, 55, 56],  # handle
        [53, 54, 55, 56, 57, 58, 59, 60, 61, 62, 63, 64, 28, 65, 66, 67],
        [68, 69, 70, 71, 72, 73, 74, 75, 76, 77, 78, 79, 80, 81, 82, 83],  # spout
        [80, 81, 82, 83, 84, 85, 86, 87, 88, 89, 90, 91, 92, 93, 94, 95],
    ]
)
#: Patches up to this index are mirrored in x as well as in y.
_FOUR_WAY = 6


def patches() -> np.ndarray:
    """All 32 patches as control nets ``(32, 4, 4, 3)``, z up.

    Each mirror copy reverses the order along t so every patch keeps the
    same orientation (a mirror flips handedness; the reversal flips it back).
    """
    out = []
    for i, idx in enumerate(PATCHES):
        net = POINTS[idx].reshape(4, 4, 3)
        out.append(net)
        out.append(net[:, ::-1] * [1, -1, 1])
        if i < _FOUR_WAY:
            out.append(net[:, ::-1] * [-1, 1, 1])
            out.append(net * [-1, -1, 1])
    return np.array(out)


def _bernstein(t: np.ndarray) -> np.ndarray:
    return np.stack([(1 - t) ** 3, 3 * t * (1 - t) ** 2, 3 * t**2 * (1 - t), t**3], -1)


def teapot(level: int = 10) -> Mesh:
    """The teapot with each patch cut into ``level``² quads (``level`` 1..64).

    Examples
    --------
    >>> m = teapot(4)
    >>> bool(abs(m.vertices[:, 1].max() - 0.525) < 1e-9)
    True
    """
    if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or not 1 <= level <= 64:
        raise LightprobeError(f"the teapot's tessellation level must be 1..64, got {level!r}")
    b = _bernstein(np.linspace(0, 1, level + 1))
    nets = patches()
    grid = np.einsum("si,tj,pijc->pstc", b, b, nets)  # (32, n+1, n+1, 3)
    n1 = level + 1
    i, j = np.meshgrid(np.arange(level), np.arange(level), indexing="ij")
    a = (i * n1 + j).ravel()
    quads = np.concatenate(
        [np.stack([a, a + n1, a + n1 + 1], -1), np.stack([a, a + n1 + 1, a + 1], -1)]
    )
    faces = np.concatenate([quads + p * n1 * n1 for p in range(len(nets))])
    verts = grid.reshape(-1, 3)
    key = np.round(verts * 1e6).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    verts, faces = verts[first], inverse.ravel()[faces]
    cross = np.cross(
        verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]]
    )
    faces = faces[np.linalg.norm(cross, axis=1) > 1e-12]
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    verts = (verts - (lo + hi) / 2) / 3.0
    verts = verts @ np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]).T  # z up -> y up
    normals = smooth_normals(verts, faces)
    if np.median(np.sum(normals * (verts - verts.mean(axis=0)), axis=1)) < 0:
        faces, normals = faces[:, ::-1], -normals
    uv = np.zeros((len(verts), 2))
    return Mesh(verts, faces, normals, uv, name="teapot")
