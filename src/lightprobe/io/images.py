"""Reading and writing image files: linear float32 pixels in, linear float32 out.

OpenImageIO reads and writes .hdr, .exr, .png, .jpg and .tif; .pfm is read and
written here (OpenImageIO's PFM row order depends on how the file is opened),
and so is a plain (one-level) .exr, its blocks compressed on every core
(:mod:`lightprobe.io.exr`).

Values are linear radiance and are never rescaled: the Radiance ``EXPOSURE``
header and the PFM scale factor are not applied.  8- and 16-bit files are
sRGB-decoded on read; LDR outputs get exposure, a tone map and the sRGB curve.
Images come out with row 0 at the top, whatever orientation the file declares.

Every problem with a file raises :class:`~lightprobe.errors.LightprobeError`
naming the file.  Writes are atomic: a temporary file in the same directory is
renamed over the target only once it is complete; a folder of outputs is
written beside the target and swapped in whole (:func:`replace_folder`).
Temporary names are ``.NAME.lightprobe-tmp-PID-XXXXXXXX``: the next write into
that folder removes those of processes that no longer run (killed mid-write).
Outputs that are devices or pipes (``/dev/stdout``) are written to as they
are, once the complete file exists, never renamed over.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import math
import os
import re
import secrets
import shutil
import stat
import sys
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from ..errors import LightprobeError, LightprobeWarning
from ..tonemap import TONEMAPS, linear_to_srgb, srgb_to_linear
from ..tonemap import tonemap as apply_tonemap
from . import exr
from .layouts import faces_to_layout, layout_rows
from .pixelformats import rgb_channels

READ_EXTENSIONS = (".exr", ".hdr", ".pfm", ".png", ".jpg", ".jpeg", ".tif", ".tiff")

# Pixel types each written format accepts; the first is the default.
WRITE_DTYPES = {
    ".exr": ("half", "float"),
    ".hdr": ("float",),
    ".pfm": ("float",),
    ".tif": ("float", "uint8", "uint16"),
    ".tiff": ("float", "uint8", "uint16"),
    ".png": ("uint8", "uint16"),
    ".jpg": ("uint8",),
    ".jpeg": ("uint8",),
}
_CHANNEL_COUNTS = {".hdr": (3,), ".pfm": (1, 3), ".jpg": (1, 3), ".jpeg": (1, 3)}
_OIIO_TYPES = {"half": oiio.HALF, "float": oiio.FLOAT, "uint8": oiio.UINT8, "uint16": oiio.UINT16}
_CHANNEL_NAMES = exr.NAMES
_ALPHA = {2: 1, 4: 3}

# OpenImageIO exposes OpenEXR's ``envmap`` header attribute as "textureformat".
_ENVMAP_TO_OIIO = exr.TEXTUREFORMAT
_ENVMAP_FROM_OIIO = {v: k for k, v in _ENVMAP_TO_OIIO.items()}

HALF_MAX = 65504.0


@dataclass(frozen=True)
class Image:
    """An image read from disk.

    Parameters
    ----------
    pixels : (H, W, C) float32 ndarray
        Linear values, row 0 at the top; channels as stored (1 = grey,
        2 = grey + alpha, 3 = RGB, 4 = RGBA).
    path : Path
        The file read.
    format : str
        OpenImageIO's format name: ``'openexr'``, ``'hdr'``, ``'png'``,
        ``'jpeg'``, ``'tiff'``, or ``'pfm'``.
    attributes : dict
        ``'envmap'``: ``'latlong'``, ``'cube'`` or None (OpenEXR's envmap
        attribute).  Can be passed back to :func:`write_image`.
    mip_levels : int
        Number of MIP levels in the file; ``pixels`` is always level 0.
    """

    pixels: np.ndarray
    path: Path
    format: str
    attributes: dict = field(default_factory=dict)
    mip_levels: int = 1


def _oiio_message(text: str) -> str:
    lines = [line.strip().rstrip(".") for line in text.splitlines() if line.strip()]
    return "; ".join(lines) or "unknown error"


def _oiio_text(get, *args) -> str:
    """A string from OpenImageIO, whose error and attribute texts may hold
    bytes that are not UTF-8 (a damaged file's): undecodable bytes become U+FFFD."""
    try:
        return get(*args)
    except UnicodeDecodeError as e:
        return bytes(e.object).decode("utf-8", "replace")


def _error(obj) -> str:
    """``obj.geterror()`` (an ImageInput, an ImageOutput or the oiio module), as one line."""
    return _oiio_message(_oiio_text(obj.geterror))


@contextlib.contextmanager
def _stderr_captured(into: list):
    """Catch what C libraries print on file descriptor 2 (libpng prints its
    own "libpng error: ..." line, which OpenImageIO's error text repeats) and
    append it to ``into`` as text."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield
        return
    with tempfile.TemporaryFile() as f:
        os.dup2(f.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            f.seek(0)
            into.append(f.read().decode("utf-8", "replace"))


def read_image(path: str | os.PathLike, *, max_memory: int | None = None) -> Image:
    """Read an image file as linear float32 pixels.

    Parameters
    ----------
    path : str or path-like
        A .exr, .hdr, .pfm, .png, .jpg/.jpeg or .tif/.tiff file.
    max_memory : int, optional
        Bytes the decoded image may take (see :func:`check_memory`; default
        75% of RAM), checked against the size the header declares before
        any pixel is decoded.

    Returns
    -------
    Image
        Level 0 of the file, row 0 at the top.  HDR values as stored; 8- and
        16-bit colour channels sRGB-decoded (alpha left linear).

    Raises
    ------
    LightprobeError
        If the file is missing, of an unsupported type, corrupt, truncated, or
        too large for memory.
    """
    p = Path(path)
    name = str(path)
    ext = p.suffix.lower()
    if ext not in READ_EXTENSIONS:
        raise LightprobeError(
            f"{name}: unsupported file type {ext or '(no extension)'!r}; "
            f"readable types are {', '.join(READ_EXTENSIONS)}"
        )
    if not p.exists():
        raise LightprobeError(f"{name}: no such file")
    if not p.is_file():
        raise LightprobeError(f"{name}: not a regular file")
    if ext == ".pfm":
        return Image(_read_pfm(p, name, max_memory), p, "pfm", {"envmap": None})
    printed: list[str] = []
    with _stderr_captured(printed) if ext == ".png" else contextlib.nullcontext():
        image = _open_oiio(p, name, max_memory)
    said = " ".join(printed).split()
    if said:  # a libpng warning on a file that was read all the same
        warnings.warn(f"{name}: {' '.join(said)}", LightprobeWarning, stacklevel=2)
    return image


def _open_oiio(p: Path, name: str, max_memory: int | None) -> Image:
    # Colour as stored even where alpha is unassociated (PNG, TIFF): OIIO would
    # otherwise premultiply it on read.
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(p), config)
    if inp is None:
        raise LightprobeError(f"{name}: cannot read the file ({_error(oiio)})")
    try:
        return _read_oiio(inp, p, name, max_memory)
    finally:
        inp.close()


def _decoded_bytes(h: int, w: int, c: int) -> int:
    """Peak bytes of reading an ``h x w x c`` image: the float32 pixels and the
    repair and decoding temporaries the size of them."""
    return 2 * estimate_bytes((h, w), c)


def _read_oiio(inp: oiio.ImageInput, p: Path, name: str, max_memory: int | None) -> Image:
    levels = 1
    while inp.seek_subimage(0, levels):
        levels += 1
    inp.seek_subimage(0, 0)
    spec = inp.spec()
    w, h, c = spec.width, spec.height, spec.nchannels
    if w < 1 or h < 1 or c < 1 or spec.depth > 1:
        raise LightprobeError(f"{name}: image has an unusable size ({w}x{h}, {c} channels)")
    check_memory(_decoded_bytes(h, w, c), max_memory, what=f"{name}: reading this {w}x{h} image")
    pixels = _read_level0(inp, spec)
    if pixels is None or inp.has_error or np.size(pixels) != h * w * c:
        raise LightprobeError(f"{name}: file is truncated or corrupt ({_error(inp)})")
    # Level 0 can be intact in a cut-short MIP-mapped file: the smallest level
    # is stored last, so reading it (a few texels) detects the truncation.
    if levels > 1 and (inp.read_image(0, levels - 1, 0, c, oiio.FLOAT) is None or inp.has_error):
        raise LightprobeError(
            f"{name}: file is truncated or corrupt (MIP level {levels - 1}: {_error(inp)})"
        )
    pixels = np.asarray(pixels, dtype=np.float32).reshape(h, w, c)
    orientation = spec.get_int_attribute("Orientation", 1)
    if orientation != 1:
        pixels = _reorient(pixels, orientation)
    if inp.format_name() != "openexr" and spec.format.basetype in (oiio.UINT8, oiio.UINT16):
        color = [i for i in range(c) if i != spec.alpha_channel]
        pixels[..., color] = srgb_to_linear(pixels[..., color])
    envmap = _ENVMAP_FROM_OIIO.get(_oiio_text(spec.get_string_attribute, "textureformat"))
    return Image(pixels, p, inp.format_name(), {"envmap": envmap}, levels)


#: Bytes of float32 a strip of scanlines holds when reading (see :func:`_read_level0`).
_STRIP_BYTES = 1 << 24


def _read_level0(inp: oiio.ImageInput, spec: oiio.ImageSpec) -> np.ndarray | None:
    """Level 0 as float32 ``(H, W, C)``, or None when reading fails.

    A scanline file is decoded in strips of rows straight into the result:
    ``read_image`` decodes into a buffer of its own and copies it out, so a
    16k lat-long peaked at two float32 copies of the image instead of one.
    A tiled file is read whole.
    """
    w, h, c = spec.width, spec.height, spec.nchannels
    if spec.tile_width > 0:
        return inp.read_image(0, 0, 0, c, oiio.FLOAT)
    pixels = np.empty((h, w, c), np.float32)
    step = max(16, _STRIP_BYTES // (4 * w * c) // 16 * 16)  # whole EXR blocks (16 rows)
    for y in range(0, h, step):
        strip = inp.read_scanlines(0, 0, spec.y + y, spec.y + min(h, y + step), 0, 0, c, oiio.FLOAT)
        if strip is None or np.size(strip) != min(step, h - y) * w * c:
            return None
        pixels[y : y + step] = np.reshape(strip, (-1, w, c))
    return pixels


def _reorient(pixels: np.ndarray, orientation: int) -> np.ndarray:
    """Apply an EXIF-style Orientation (2..8) so that row 0 is the top."""
    h, w, c = pixels.shape
    buf = oiio.ImageBuf(oiio.ImageSpec(w, h, c, oiio.FLOAT))
    buf.set_pixels(oiio.ROI(), pixels)
    buf.specmod().attribute("Orientation", orientation)
    out = oiio.ImageBufAlgo.reorient(buf)
    return np.asarray(out.get_pixels(oiio.FLOAT), dtype=np.float32).reshape(
        out.spec().height, out.spec().width, c
    )


def _read_pfm(p: Path, name: str, max_memory: int | None = None) -> np.ndarray:
    """Read a PFM file: header ``PF|Pf``, ``W H``, scale (< 0: little-endian), rows bottom first."""
    data = p.read_bytes()
    header = re.match(rb"(P[Ff])\s+(\d+)\s+(\d+)\s+(\S+)\s", data)
    try:
        w, h, scale = int(header[2]), int(header[3]), float(header[4])
    except (TypeError, ValueError):
        raise LightprobeError(f"{name}: not a PFM file (bad header)") from None
    if w < 1 or h < 1:
        raise LightprobeError(f"{name}: image has an unusable size ({w}x{h})")
    c = 3 if header[1] == b"PF" else 1
    check_memory(_decoded_bytes(h, w, c), max_memory, what=f"{name}: reading this {w}x{h} image")
    start = header.end()
    row_bytes = w * c * 4
    rows = (len(data) - start) // row_bytes
    if rows < h:
        raise LightprobeError(f"{name}: file is truncated (read {rows} of {h} scanlines)")
    pixels = np.frombuffer(data, dtype="<f4" if scale < 0 else ">f4", count=w * h * c, offset=start)
    return pixels.reshape(h, w, c)[::-1].astype(np.float32)


def _write_pfm(tmp: Path, data: np.ndarray) -> None:
    h, w, c = data.shape
    header = f"{'PF' if c == 3 else 'Pf'}\n{w} {h}\n-1.0\n".encode("ascii")
    with open(tmp, "wb") as f:
        f.write(header)
        f.write(np.ascontiguousarray(data[::-1], dtype="<f4").tobytes())


def write_image(
    path: str | os.PathLike,
    pixels: np.ndarray,
    *,
    exposure: float = 0.0,
    tonemap: str = "aces",
    dtype: str | None = None,
    attributes: dict | None = None,
    mips: list[np.ndarray] | None = None,
    layout: str | None = None,
) -> None:
    """Write pixels to an image file, atomically.

    The format comes from the extension.  HDR storage (.exr, .hdr, .pfm, and
    .tif with ``dtype`` 'float') keeps the linear values unscaled;
    ``exposure`` and ``tonemap`` apply only to 8/16-bit outputs (.png, .jpg,
    .tif with 'uint8'/'uint16'), which get ``2 ** exposure``, the tone map
    and the sRGB curve on colour channels (alpha is clipped to [0, 1]).

    Parameters
    ----------
    path : str or path-like
        Output file; its directory must exist.
    pixels : (H, W, C) or (H, W) ndarray
        Linear values; C = 1 (grey), 2 (grey + alpha), 3 (RGB) or 4 (RGBA).
        .hdr stores 3 (grey is written as R = G = B), .pfm and .jpg 1 or 3.
    exposure : float
        Exposure in stops for LDR outputs.
    tonemap : {'aces', 'reinhard', 'clamp'}
        Tone map for LDR outputs.
    dtype : str, optional
        Stored pixel type: .exr 'half' (default, ZIP-compressed) or 'float';
        .tif 'float' (default), 'uint8' or 'uint16'; .png 'uint8'
        (default) or 'uint16'.  Half values beyond +-65504 are clamped with a
        :class:`~lightprobe.errors.LightprobeWarning` (see :func:`half_pixels`;
        float16 ``pixels`` are stored as they are).
    attributes : dict, optional
        Metadata.  ``'envmap'`` ('latlong', 'cube' or None) becomes OpenEXR's
        envmap attribute; other str/int/float values are stored under their
        name where the format allows.
    mips : list of (H/2^k, W/2^k, C) ndarray, optional
        .exr only: further MIP levels, each axis halved (rounding down, at
        least 1) down to 1x1, as OpenEXR needs; written as a tiled,
        mip-mapped file (the OpenEXR ``envmap`` cube map with mips, for
        instance).  A chain of other sizes, or one that stops early, is
        refused.
    layout : str, optional
        ``pixels`` are a cube's ``(6, N, N, C)`` faces, written packed into
        this layout (:func:`~lightprobe.io.layouts.faces_to_layout`); a plain
        .exr is written band by band from the faces
        (:func:`~lightprobe.io.layouts.layout_rows`), never packed whole.

    Raises
    ------
    LightprobeError
        If the type, channel count or dtype is unsupported, the directory is
        not writable, or writing fails; no partial file is left behind.
    """
    p = Path(path)
    name = str(path)
    ext = p.suffix.lower()
    if ext not in WRITE_DTYPES:
        raise LightprobeError(
            f"{name}: cannot write file type {ext or '(no extension)'!r}; "
            f"writable types are {', '.join(WRITE_DTYPES)}"
        )
    if tonemap not in TONEMAPS:
        raise LightprobeError(
            f"unknown tone map {tonemap!r}; choose one of {', '.join(sorted(TONEMAPS))}"
        )
    stored = stored_dtype(p, dtype)
    if stored is None:
        raise LightprobeError(
            f"{name}: a {ext} file cannot store dtype {dtype!r}; "
            f"choose one of {', '.join(WRITE_DTYPES[ext])}"
        )
    dtype = stored
    own = ext == ".exr" and not mips and set(attributes or {}) <= {"envmap"}
    pixels = np.asarray(pixels)
    if layout is not None:
        _check_channels(pixels.shape[-1], ext, name)
        if own:  # our EXR writer takes the packed image's rows from the faces
            _write_exr_cube(p, pixels, layout, dtype, _envmap(attributes or {}, name), name)
            return
        pixels = faces_to_layout(pixels, layout)
    if pixels.ndim == 2:
        pixels = pixels[..., None]
    if pixels.ndim != 3 or pixels.shape[0] < 1 or pixels.shape[1] < 1:
        raise LightprobeError(
            f"{name}: pixels must be an (H, W, C) array, got shape {tuple(pixels.shape)}"
        )
    if ext == ".hdr" and pixels.shape[2] == 1:  # Radiance RGBE is RGB: grey is R = G = B
        pixels = rgb_channels(pixels)
    h, w, c = pixels.shape
    _check_channels(c, ext, name)
    if own:  # A plain half or float EXR: our own writer, its blocks made in parallel.
        data = _exr_ready(pixels, dtype, name, stacklevel=3)
        spec = exr.Spec(_envmap(attributes or {}, name), dtype)
        atomic_write(p, lambda tmp: _write_file(tmp, [data], spec, name), name)
        return
    if dtype in ("uint8", "uint16"):
        data = _encode_ldr(pixels, dtype, exposure, tonemap)
    elif dtype == "half":
        data = half_pixels(pixels, name, stacklevel=3)
    else:
        data = np.ascontiguousarray(pixels, dtype=np.float32)
    spec = oiio.ImageSpec(w, h, c, _OIIO_TYPES[dtype])
    spec.channelnames = _CHANNEL_NAMES[c]
    spec.alpha_channel = _ALPHA.get(c, -1)
    # Our colour is not premultiplied: stop OIIO dividing it by alpha for PNG/TIFF.
    spec.attribute("oiio:UnassociatedAlpha", 1)
    if ext == ".exr":
        spec.attribute("compression", "zip")
    if ext in (".tif", ".tiff"):
        # OIIO 3.2 reports "failed TIFFWriteCustomDirectory() of the Exif data" otherwise.
        spec.attribute("tiff:write_exif", 0)
    for key, value in (attributes or {}).items():
        _set_attribute(spec, key, value, name)
    levels = [data]
    if mips:
        if ext != ".exr":
            raise LightprobeError(f"{name}: only .exr files store MIP levels")
        problem = _mip_chain_problem([pixels.shape, *(np.shape(m) for m in mips)])
        if problem:
            raise LightprobeError(f"{name}: {problem}")
        if not (attributes or {}).get("envmap"):
            spec.attribute("textureformat", "Plain Texture")  # OIIO's EXR writer mips textures only
        if dtype == "half":
            levels += [half_pixels(m, name, stacklevel=3) for m in mips]
        else:
            levels += [np.ascontiguousarray(m, np.float32) for m in mips]
        spec.attribute("openexr:levelmode", 1)
        spec.tile_width = spec.tile_height = 64  # one tile size on every level, as OpenEXR needs
    atomic_write(p, lambda tmp: _write_file(tmp, levels, spec, name), name)


def _check_channels(c: int, ext: str, name: str) -> None:
    counts = _CHANNEL_COUNTS.get(ext, (1, 2, 3, 4))
    if c not in counts:
        raise LightprobeError(
            f"{name}: a {ext} file stores {' or '.join(map(str, counts))} channels, got {c}"
        )


def _exr_ready(pixels: np.ndarray, dtype: str, name: str, stacklevel: int) -> np.ndarray:
    """``pixels`` for our EXR writer to store as ``dtype`` ('half' or 'float'),
    which casts them block by block: for half, :func:`half_ready`'s (the file
    then holds :func:`half_pixels`' values bit for bit); for float, float32.
    ``stacklevel`` is a warning's, counted from here."""
    if dtype == "half":
        return half_ready(pixels, name, stacklevel=stacklevel + 1)
    return np.ascontiguousarray(pixels, dtype=np.float32)


def _write_exr_cube(p: Path, faces, layout: str, dtype: str, envmap, name: str) -> None:
    """A cube's faces packed into ``layout``, written by our EXR writer band by
    band (:func:`~lightprobe.io.layouts.layout_rows`), atomically."""
    faces = _exr_ready(np.asarray(faces), dtype, name, stacklevel=4)
    spec = exr.Spec(envmap, dtype)
    shape, rows = layout_rows(faces, layout, spec.store)  # bands made in the stored type
    atomic_write(p, lambda tmp: exr.write_rows(tmp, shape, rows, spec.store, envmap), name)


def _mip_chain_problem(shapes: list[tuple]) -> str | None:
    """What is wrong with a MIP chain of ``(h, w, c)`` shapes, or None.

    OpenEXR's levels halve each axis, rounding down, to 1x1; a file whose
    chain stops before that lists levels it does not hold.
    """
    h, w, c = shapes[0]
    for k, shape in enumerate(shapes[1:], 1):
        want = (max(1, h >> k), max(1, w >> k), c)
        if tuple(shape) != want:
            got = "x".join(map(str, shape))
            return f"MIP level {k} is {got}, expected {'x'.join(map(str, want))}"
    if max(shapes[-1][:2]) > 1:
        return (
            f"the MIP chain stops at {shapes[-1][0]}x{shapes[-1][1]}; "
            "OpenEXR needs every level down to 1x1"
        )
    return None


def _encode_ldr(pixels: np.ndarray, dtype: str, exposure: float, method: str) -> np.ndarray:
    c = pixels.shape[2]
    alpha = _ALPHA.get(c)
    color = slice(0, alpha)
    x = pixels.astype(np.float32, copy=False)
    out = np.empty(x.shape, dtype=np.float32)
    out[..., color] = linear_to_srgb(apply_tonemap(x[..., color], method, exposure))
    if alpha is not None:
        out[..., alpha] = np.clip(np.nan_to_num(x[..., alpha]), 0.0, 1.0)
    top = np.iinfo(dtype).max
    return np.rint(out * top).astype(dtype)


def stored_dtype(path: str | os.PathLike, dtype: str | None = None) -> str | None:
    """The pixel type :func:`write_image` stores for ``path`` and ``dtype``.

    ``dtype``, else the extension's default; None where the file type cannot
    be written or cannot store ``dtype`` (:func:`write_image` then refuses it).
    """
    allowed = WRITE_DTYPES.get(Path(path).suffix.lower(), ())
    stored = dtype or (allowed[0] if allowed else None)
    return stored if stored in allowed else None


def half_pixels(pixels: np.ndarray, name: str = "pixels", *, stacklevel: int = 2) -> np.ndarray:
    """``pixels`` as the float16 values a half-float file stores.

    Finite values beyond +-65504 are clamped to it with a
    :class:`~lightprobe.errors.LightprobeWarning`; NaN and +-Inf stay as
    they are.  The rest is rounded to nearest, ties to even, from float32:
    bit for bit OpenImageIO's own conversion, done here because numpy's
    is faster and OpenImageIO then writes the values as they are.  float16
    input is returned as is (contiguous).

    Parameters
    ----------
    pixels : ndarray
        Linear values.
    name : str
        What to call the data in the warning, usually the file name.
    stacklevel : int
        The warning's, as :func:`warnings.warn` counts it from here: 2 is the caller.

    Returns
    -------
    float16 ndarray, C-contiguous
    """
    data = half_ready(pixels, name, stacklevel=stacklevel + 1)
    return data if data.dtype == np.float16 else data.astype(np.float16)


def half_ready(pixels: np.ndarray, name: str = "pixels", *, stacklevel: int = 2) -> np.ndarray:
    """``pixels`` clamped as :func:`half_pixels` clamps them, still float32
    (C-contiguous; float16 input is returned as it is): what a writer that
    casts to half later, a block at a time, takes.  Parameters as
    :func:`half_pixels`'."""
    x = np.asarray(pixels)
    if x.dtype == np.float16:
        return np.ascontiguousarray(x)
    return _clamp_half(np.ascontiguousarray(x, dtype=np.float32), name, stacklevel + 1)


def _clamp_half(data: np.ndarray, name: str, stacklevel: int) -> np.ndarray:
    if data.size and -HALF_MAX <= data.min() and data.max() <= HALF_MAX:
        return data  # the usual case, without full-size temporaries (NaN fails the test)
    over = np.isfinite(data) & (np.abs(data) > HALF_MAX)
    n = int(np.count_nonzero(over))
    if n:
        warnings.warn(
            f"{name}: {n} values beyond the half-float limit 65504 were clamped to it; "
            "write with dtype='float' to keep them",
            LightprobeWarning,
            stacklevel=stacklevel,
        )
        data = np.where(over, np.copysign(np.float32(HALF_MAX), data), data)
    return data


def _envmap(attributes: dict, name: str) -> str | None:
    """The ``envmap`` of ``attributes`` ('latlong', 'cube' or None), checked."""
    value = attributes.get("envmap")
    if value is not None and value not in _ENVMAP_TO_OIIO:
        raise LightprobeError(f"{name}: envmap must be 'latlong', 'cube' or None, not {value!r}")
    return value


def _set_attribute(spec: oiio.ImageSpec, key: str, value: object, name: str) -> None:
    if key == "envmap":
        if _envmap({key: value}, name) is None:
            return
        spec.attribute("textureformat", _ENVMAP_TO_OIIO[value])
        # "textureformat" alone makes OIIO's OpenEXR writer expect a MIP chain,
        # and its close() then leaves the file unfinished: ask for one level.
        spec.attribute("openexr:levelmode", 0)
    elif isinstance(value, str | int | float):
        spec.attribute(key, value)
    else:
        raise LightprobeError(
            f"{name}: attribute {key!r} must be a string or a number, not {type(value).__name__}"
        )


_TEMP = re.compile(
    r"^\.(?P<name>.+)\.lightprobe-(?P<kind>tmp|old)-(?P<pid>\d+)-[0-9a-f]{8}(\.[^.]*)?$"
)
_SWEPT: set[str] = set()
#: Temporary files and folders of this process not yet renamed into place
#: (removed by :func:`discard_temps`, e.g. on Ctrl-C).
LIVE_TEMPS: set[Path] = set()


def temp_name(path: str | os.PathLike, kind: str = "tmp") -> Path:
    """A fresh temporary name beside ``path``: ``.NAME.lightprobe-tmp-PID-XXXXXXXX.EXT``.

    It keeps the extension (OpenImageIO picks the format from it) and names
    this process, so that :func:`sweep_temps` can tell a dead writer's leftovers.
    """
    p = Path(path)
    return p.with_name(
        f".{p.name}.lightprobe-{kind}-{os.getpid()}-{secrets.token_hex(4)}{p.suffix}"
    )


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's process (EPERM): alive
        return True
    return True


def sweep_temps(folder: str | os.PathLike) -> list[Path]:
    """Remove the temporary files and folders that writers killed mid-write
    (their PID no longer runs) left in ``folder``; returns what was removed.

    A folder set aside by :func:`replace_folder` whose target is missing (the
    writer died between its two renames) is put back instead.  Done once per
    folder and process; errors are ignored (another process may sweep too).
    """
    key = os.path.abspath(folder)
    if key in _SWEPT:
        return []
    _SWEPT.add(key)
    removed = []
    try:
        entries = list(os.scandir(key))
    except OSError:
        return removed
    for entry in entries:
        m = _TEMP.match(entry.name)
        if not m or _alive(int(m["pid"])):
            continue
        path = Path(entry.path)
        target = path.with_name(m["name"])
        try:
            if m["kind"] == "old" and entry.is_dir(follow_symlinks=False) and not target.exists():
                os.rename(path, target)
                continue
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(path)
            else:
                path.unlink()
            removed.append(path)
        except OSError:
            pass
    return removed


def discard_temps() -> None:
    """Remove this process's temporary files and folders (before leaving on Ctrl-C)."""
    for path in list(LIVE_TEMPS):
        with contextlib.suppress(OSError):
            shutil.rmtree(path) if path.is_dir() else path.unlink()
        LIVE_TEMPS.discard(path)


def _special(p: Path) -> bool:
    """Whether ``p`` is an output to write to as it is, never rename over: a
    character device or a pipe (``/dev/null``, a terminal, ``/dev/stdout``), or
    a link into ``/proc`` (``/dev/stdout`` when the shell sent it to a file)."""
    try:
        mode = os.stat(p).st_mode
    except OSError:
        return False
    if stat.S_ISBLK(mode) or stat.S_ISSOCK(mode):
        raise LightprobeError(f"{p}: is a block device or a socket, not an output file")
    return stat.S_ISCHR(mode) or stat.S_ISFIFO(mode) or _through_proc(p)


def _through_proc(p: Path) -> bool:
    """Whether ``p`` is, or links through, ``/proc`` (``/dev/stdout`` -> ``/proc/self/fd/1``)."""
    q = os.path.abspath(p)
    for _ in range(16):
        if q == "/proc" or q.startswith("/proc/"):
            return True
        if not os.path.islink(q):
            return False
        q = os.path.join(os.path.dirname(q), os.readlink(q))
    return False


def atomic_write(path: str | os.PathLike, writer, name: str | None = None) -> None:
    """Call ``writer(tmp)`` on a temporary file beside ``path``, then rename it.

    The temporary name (:func:`temp_name`) keeps the extension (OpenImageIO
    picks the format from it).  On any failure the temporary file is removed
    and the old ``path``, if any, is untouched; one left by a killed process
    is removed by the next write into that folder (:func:`sweep_temps`).
    Where ``path`` is a device or a pipe (``/dev/stdout``), the complete file
    is written to a private temporary folder first, then copied into it.
    """
    p = Path(path)
    name = str(path) if name is None else name
    if _special(p):
        with tempfile.TemporaryDirectory(prefix="lightprobe-") as folder:
            LIVE_TEMPS.add(Path(folder))
            tmp = Path(folder) / f"out{p.suffix}"
            try:
                writer(tmp)
                with open(tmp, "rb") as src, open(p, "ab") as dst:
                    shutil.copyfileobj(src, dst)
            except OSError as e:
                raise LightprobeError(f"{name}: cannot write ({e.strerror})") from e
            finally:
                LIVE_TEMPS.discard(Path(folder))
        return
    sweep_temps(p.parent)
    tmp = temp_name(p)
    try:
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    except FileNotFoundError as e:
        if p.parent.is_dir():  # a file system that makes no files there (/proc, /sys)
            raise LightprobeError(f"{name}: cannot write, {p.parent} takes no new files") from e
        raise LightprobeError(f"{name}: cannot write, directory {p.parent} does not exist") from e
    except PermissionError as e:
        raise LightprobeError(f"{name}: cannot write, permission denied in {p.parent}") from e
    except OSError as e:
        raise LightprobeError(f"{name}: cannot write ({e.strerror})") from e
    LIVE_TEMPS.add(tmp)
    try:
        writer(tmp)
        os.replace(tmp, p)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise LightprobeError(f"{name}: cannot write ({e.strerror})") from e
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        LIVE_TEMPS.discard(tmp)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step (Linux ``renameat2(RENAME_EXCHANGE)``);
    False where the system cannot."""
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    return fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0


def _listed(manifest) -> set[str]:
    """First path components of every ``file`` / ``files`` entry of a manifest."""
    names: set[str] = set()
    if isinstance(manifest, dict):
        for key, value in manifest.items():
            for v in value if key == "files" and isinstance(value, list) else [value]:
                if key in ("file", "files") and isinstance(v, str):
                    names.add(Path(v).parts[0] if Path(v).parts else v)
                else:
                    names |= _listed(v)
    elif isinstance(manifest, list):
        for v in manifest:
            names |= _listed(v)
    return names


def _check_replaceable(p: Path, name: str) -> None:
    """Refuse to replace a folder holding anything but a previous output set
    (the files its ``manifest.json`` lists)."""
    if not p.is_dir():
        raise LightprobeError(f"{name}: exists and is not a folder")
    present = set(os.listdir(p))
    if not present:
        return
    try:
        listed = _listed(json.loads((p / "manifest.json").read_text(encoding="utf-8")))
    except (OSError, ValueError):
        listed = set()
    other = sorted(present - listed - {"manifest.json"})
    if "manifest.json" not in present or other:
        shown = ", ".join(other[:3]) + (", ..." if len(other) > 3 else "")
        raise LightprobeError(
            f"{name}: holds files this output set would replace but lightprobe did not write "
            f"({shown or 'no manifest.json'}); choose a new or empty folder"
        )


@contextlib.contextmanager
def replace_folder(path: str | os.PathLike):
    """Write a folder of outputs as one set: yields a new temporary folder
    beside ``path``; once the block ends without error it takes ``path``'s
    place in one swap (the previous set, if any, is then deleted), so a
    reader sees the old set or the new one, never a mix.  On any error
    (Ctrl-C and kill -9 included, see :func:`sweep_temps`) the temporary
    folder goes and ``path`` stays as it was; a ``path`` that did not exist
    is not created.

    An existing ``path`` must be empty or hold only what its ``manifest.json``
    lists (a previous output set): anything else is refused, never deleted.
    """
    p = Path(os.path.abspath(path))
    if p == Path.cwd() or p in Path.cwd().parents:
        raise LightprobeError(
            f"{path}: is the current folder or holds it; name a folder inside it to write into"
        )
    if p.exists():
        _check_replaceable(p, str(path))
    made = [d for d in (p.parent, *p.parent.parents) if not d.exists()]
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise LightprobeError(f"{path}: cannot create the folder ({e.strerror})") from e
    sweep_temps(p.parent)
    tmp = temp_name(p)
    LIVE_TEMPS.add(tmp)
    try:
        try:
            tmp.mkdir()
        except OSError as e:
            raise LightprobeError(f"{path}: cannot write in {p.parent} ({e.strerror})") from e
        yield tmp
        try:
            if not p.exists():
                os.rename(tmp, p)
            elif _exchange(tmp, p):
                shutil.rmtree(tmp)
            else:
                old = temp_name(p, "old")
                os.rename(p, old)
                os.rename(tmp, p)
                shutil.rmtree(old, ignore_errors=True)
        except OSError as e:
            raise LightprobeError(f"{path}: cannot replace the folder ({e.strerror})") from e
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        for d in made:  # the parents this call made, innermost first
            with contextlib.suppress(OSError):
                d.rmdir()
        raise
    finally:
        LIVE_TEMPS.discard(tmp)


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write a text file atomically (see :func:`atomic_write`)."""
    atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def _write_file(tmp: Path, levels: list[np.ndarray], spec, name: str) -> None:
    """Write ``levels`` (one image, or a MIP chain) to ``tmp`` completely or raise:
    with OpenImageIO for an ``oiio.ImageSpec``, our own EXR writer for an
    :class:`exr.Spec`."""
    if tmp.suffix.lower() == ".pfm":
        _write_pfm(tmp, levels[0])
        return
    if isinstance(spec, exr.Spec):
        exr.write(tmp, levels[0], spec.envmap, dtype=spec.store)
        return
    out = oiio.ImageOutput.create(str(tmp))
    if out is None:
        raise LightprobeError(f"{name}: cannot write ({_error(oiio)})")
    ok = out.open(str(tmp), spec) and out.write_image(levels[0])
    for level in levels[1:]:
        sub = oiio.ImageSpec(spec)
        sub.width, sub.height = level.shape[1], level.shape[0]
        sub.full_width, sub.full_height = sub.width, sub.height
        ok = ok and out.open(str(tmp), sub, "AppendMIPLevel") and out.write_image(level)
    ok = out.close() and ok
    if not ok or out.has_error:
        raise LightprobeError(f"{name}: writing failed ({_error(out)})")


def refuse_nonfinite(pixels: np.ndarray, name: str = "pixels") -> None:
    """Refuse an output holding NaN or +-Inf values, naming how many texels do.

    Inputs are checked on reading (:func:`check_finite`); a result can still
    overflow, e.g. resampling texels near the float32 limit (3.4e38) gives Inf.

    Raises
    ------
    LightprobeError
        "NAME: 3 of 49152 texels are not finite (NaN or Inf) ...".
    """
    x = np.asarray(pixels)
    if x.size == 0 or not np.issubdtype(x.dtype, np.floating):
        return
    if np.isfinite(x.min()) and np.isfinite(x.max()):  # NaN propagates: one pass, no temporaries
        return
    texels = ~np.isfinite(x).reshape(-1, x.shape[-1] if x.ndim >= 3 else 1).all(axis=-1)
    raise LightprobeError(
        f"{name}: {int(np.count_nonzero(texels))} of {texels.size} texels are not finite "
        "(NaN or Inf, e.g. values near the float32 limit that overflowed); nothing written"
    )


def check_finite(pixels: np.ndarray, policy: str = "error", name: str = "pixels") -> np.ndarray:
    """Find NaN, +-Inf and negative values and reject or repair them.

    Parameters
    ----------
    pixels : ndarray
        Linear radiance.
    policy : {'error', 'zero', 'clamp'}
        ``'error'`` raises if any such value exists.  ``'zero'`` sets NaN,
        +-Inf and negatives to 0.  ``'clamp'`` sets NaN, -Inf and negatives
        to 0 and +Inf to the largest finite value in ``pixels`` (a saturated
        sun stays the brightest texel without making integrals infinite).
        Repairs emit a :class:`~lightprobe.errors.LightprobeWarning` with the
        counts.
    name : str
        What to call the data in messages, usually the file name.

    Returns
    -------
    ndarray
        ``pixels`` itself when nothing needed repair, else a repaired copy.

    Raises
    ------
    LightprobeError
        Under ``'error'`` when bad values exist, naming their counts.
    """
    if policy not in ("error", "zero", "clamp"):
        raise LightprobeError(
            f"unknown policy {policy!r} for non-finite values; choose error, zero or clamp"
        )
    x = np.asarray(pixels)
    if x.size == 0:
        return x
    lo, hi = x.min(), x.max()  # NaN propagates: two passes and no temporaries decide the usual case
    if np.isfinite(lo) and np.isfinite(hi) and lo >= 0:
        return x
    finite = np.isfinite(x)
    counts = {
        "NaN": int(np.count_nonzero(np.isnan(x))),
        "+Inf": int(np.count_nonzero(np.isposinf(x))),
        "-Inf": int(np.count_nonzero(np.isneginf(x))),
        "negative": int(np.count_nonzero(finite & (x < 0))),
    }
    found = [f"{n} {kind}" for kind, n in counts.items() if n]
    listed = ", ".join(found[:-1]) + (" and " if len(found) > 1 else "") + found[-1]
    if policy == "error":
        raise LightprobeError(
            f"{name}: has {listed} values out of {x.size}; repair them with the "
            "'zero' or 'clamp' policy (nonfinite)",
            param="nonfinite",
        )
    top = np.max(x, where=finite, initial=0.0) if policy == "clamp" else 0.0
    out = np.nan_to_num(x, nan=0.0, posinf=top, neginf=0.0)
    np.maximum(out, 0, out=out)
    warnings.warn(
        f"{name}: repaired {listed} values ({policy!r} policy)", LightprobeWarning, stacklevel=2
    )
    return out


def estimate_bytes(shape: tuple[int, ...], channels: int, itemsize: int = 4) -> int:
    """Bytes needed for an array of ``shape + (channels,)``.

    Parameters
    ----------
    shape : tuple of int
        Spatial shape, e.g. ``(H, W)`` or ``(6, N, N)``.
    channels : int
        Channels per texel.
    itemsize : int
        Bytes per value (4 for float32).

    Returns
    -------
    int
    """
    return math.prod(shape) * channels * itemsize


def default_memory_limit() -> int | None:
    """75% of physical memory in bytes, or None where it cannot be read."""
    try:
        return int(0.75 * os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return None


def _format_bytes(n: float) -> str:
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{int(n)} bytes"


def check_memory(
    nbytes: int,
    limit_bytes: int | None = None,
    what: str = "output",
    hint: str | None = None,
    param: str | tuple[str, ...] | None = None,
) -> None:
    """Refuse work that would need more memory than allowed.

    Parameters
    ----------
    nbytes : int
        Bytes the work needs (see :func:`estimate_bytes`).
    limit_bytes : int, optional
        The limit; default :func:`default_memory_limit` (no check where
        unknown).
    what : str
        What needs the memory, starting the message.
    hint : str, optional
        Advice appended to the message, e.g. ``'choose a smaller --size'``.
    param : str or tuple of str, optional
        The parameters the hint names, for the error's ``param``.

    Raises
    ------
    LightprobeError
        E.g. "output would need 48.0 GiB, more than max_memory 8.0 GiB;
        choose a smaller size" (the command line says ``--max-memory``).
    """
    limit = default_memory_limit() if limit_bytes is None else limit_bytes
    if limit is not None and nbytes > limit:
        message = (
            f"{what} would need {_format_bytes(nbytes)}, "
            f"more than max_memory {_format_bytes(limit)}"
        )
        named = (param,) if isinstance(param, str) else tuple(param or ())
        raise LightprobeError(message + (f"; {hint}" if hint else ""), param=("max_memory", *named))
