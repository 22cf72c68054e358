"""Cube-map layouts on disk: crosses, strips and six separate files.

In memory a cube is ``(6, N, N, C)``: faces +X, -X, +Y, -Y, +Z, -Z, each
oriented as the OpenGL cube-map table says (README, Conventions).  A layout
packs those same face images into one image of square cells:

- ``hcross`` (4x3 cells): middle row -X, +Z, +X, -Z; +Y above and -Y below +Z.
- ``vcross`` (3x4 cells): +Y / -X +Z +X / -Y / -Z, the -Z face rotated 180
  degrees, in the middle column.
- ``hstrip`` (6x1 cells) and ``vstrip`` (1x6 cells): faces in order.

Faces are stored unrotated (except -Z in ``vcross``), so adjacent cells of a
cross share their edges.  Empty cells of a cross are 0.  The ``faces`` layout
(six files) is described by :func:`face_paths`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import LightprobeError


@dataclass(frozen=True)
class Layout:
    """A grid of square cells holding the six faces.

    Parameters
    ----------
    cols, rows : int
        Grid size in cells.
    cells : tuple of (row, col, rotated) for each face +X, -X, +Y, -Y, +Z, -Z
        Where each face goes; ``rotated`` means stored rotated by 180 degrees.
    """

    cols: int
    rows: int
    cells: tuple[tuple[int, int, bool], ...]


LAYOUTS: dict[str, Layout] = {
    "hcross": Layout(
        4,
        3,
        ((1, 2, False), (1, 0, False), (0, 1, False), (2, 1, False), (1, 1, False), (1, 3, False)),
    ),
    "vcross": Layout(
        3,
        4,
        ((1, 2, False), (1, 0, False), (0, 1, False), (2, 1, False), (1, 1, False), (3, 1, True)),
    ),
    "hstrip": Layout(6, 1, tuple((0, f, False) for f in range(6))),
    "vstrip": Layout(1, 6, tuple((f, 0, False) for f in range(6))),
}

FACE_SUFFIXES = ("_px", "_nx", "_py", "_ny", "_pz", "_nz")


def _layout(name: str) -> Layout:
    if name not in LAYOUTS:
        raise LightprobeError(
            f"unknown cube layout {name!r}; choose one of {', '.join(sorted(LAYOUTS))}"
        )
    return LAYOUTS[name]


def faces_to_layout(faces: np.ndarray, layout: str) -> np.ndarray:
    """Pack six cube faces into one image.

    Parameters
    ----------
    faces : (6, N, N, C) ndarray
        Faces +X, -X, +Y, -Y, +Z, -Z in GL orientation.
    layout : {'hcross', 'vcross', 'hstrip', 'vstrip'}
        Arrangement of the cells.

    Returns
    -------
    (rows * N, cols * N, C) ndarray
        The packed image, same dtype as ``faces``; empty cells are 0.

    Raises
    ------
    LightprobeError
        If the layout is unknown or ``faces`` is not six square faces.
    """
    shape, rows = layout_rows(faces, layout)
    return rows(0, shape[0])


def layout_rows(faces: np.ndarray, layout: str, dtype=None):
    """The image :func:`faces_to_layout` packs, a band of rows at a time.

    Parameters
    ----------
    faces : (6, N, N, C) ndarray
        Faces +X, -X, +Y, -Y, +Z, -Z in GL orientation.
    layout : {'hcross', 'vcross', 'hstrip', 'vstrip'}
        Arrangement of the cells.
    dtype : numpy dtype, optional
        The rows' type (default ``faces``'); faces are cast as
        :meth:`numpy.ndarray.astype` casts.

    Returns
    -------
    shape : tuple (rows * N, cols * N, C)
        The packed image's shape.
    rows : callable
        ``rows(y0, y1)`` is the packed image's rows ``y0:y1``, a new
        ``(y1 - y0, cols * N, C)`` array (empty cells 0), made from the faces
        alone: a writer takes the image band by band without it ever
        existing whole (a cross's empty cells are half of it).

    Raises
    ------
    LightprobeError
        If the layout is unknown or ``faces`` is not six square faces.
    """
    spec = _layout(layout)
    faces = np.asarray(faces)
    if faces.ndim != 4 or faces.shape[0] != 6 or faces.shape[1] != faces.shape[2]:
        raise LightprobeError(
            f"a cube needs faces of shape (6, N, N, C), got shape {tuple(faces.shape)}"
        )
    n, c = faces.shape[1], faces.shape[3]
    dtype = np.dtype(dtype or faces.dtype)
    width = spec.cols * n
    cells = [(face[::-1, ::-1] if rotated else face, row * n, col * n)
             for face, (row, col, rotated) in zip(faces, spec.cells, strict=True)]  # fmt: skip

    def rows(y0: int, y1: int) -> np.ndarray:
        band = np.zeros((y1 - y0, width, c), dtype)
        for face, top, left in cells:
            a, b = max(y0, top), min(y1, top + n)
            if a < b:
                band[a - y0 : b - y0, left : left + n] = face[a - top : b - top]
        return band

    return (spec.rows * n, width, c), rows


def layout_to_faces(image: np.ndarray, layout: str) -> np.ndarray:
    """Unpack the six cube faces from one image.

    Parameters
    ----------
    image : (H, W, C) ndarray
        A packed image with ``W = cols * N`` and ``H = rows * N``.
    layout : {'hcross', 'vcross', 'hstrip', 'vstrip'}
        Arrangement of the cells.

    Returns
    -------
    (6, N, N, C) ndarray
        Faces +X, -X, +Y, -Y, +Z, -Z in GL orientation (a new array).

    Raises
    ------
    LightprobeError
        If the layout is unknown or the image size does not fit it.
    """
    spec = _layout(layout)
    image = np.asarray(image)
    if image.ndim != 3:
        raise LightprobeError(
            f"{layout} layout needs an (H, W, C) image, got shape {tuple(image.shape)}"
        )
    h, w = image.shape[:2]
    n = w // spec.cols
    if n == 0 or w != spec.cols * n or h != spec.rows * n:
        raise LightprobeError(
            f"{layout} layout needs a {spec.cols}:{spec.rows} image of square cells "
            f"(width divisible by {spec.cols}, height by {spec.rows}), got {w}x{h}"
        )
    faces = np.empty((6, n, n, image.shape[2]), dtype=image.dtype)
    for face, (row, col, rotated) in zip(faces, spec.cells, strict=True):
        cell = image[row * n : (row + 1) * n, col * n : (col + 1) * n]
        face[...] = cell[::-1, ::-1] if rotated else cell
    return faces


def guess_layout(height: int, width: int) -> str | None:
    """Guess a single-image cube layout from the image's aspect ratio.

    Parameters
    ----------
    height, width : int
        Image size in pixels.

    Returns
    -------
    str or None
        ``'hcross'`` for 4:3, ``'vcross'`` for 3:4, ``'hstrip'`` for 6:1,
        ``'vstrip'`` for 1:6, None for any other ratio.
    """
    if height <= 0 or width <= 0:
        return None
    for name, spec in LAYOUTS.items():
        if width * spec.rows == height * spec.cols:
            return name
    return None


def face_paths(path: str | os.PathLike) -> list[Path]:
    """File names of the ``faces`` layout: one file per face.

    Parameters
    ----------
    path : str or path-like
        The base name, e.g. ``sky.exr``.

    Returns
    -------
    list of 6 Path
        ``sky_px.exr``, ``sky_nx.exr``, ``sky_py.exr``, ``sky_ny.exr``,
        ``sky_pz.exr``, ``sky_nz.exr`` (faces +X, -X, +Y, -Y, +Z, -Z).
    """
    p = Path(path)
    return [p.with_name(f"{p.stem}{suffix}{p.suffix}") for suffix in FACE_SUFFIXES]
