"""KTX 1.1 files, as cmft and Filament's cmgen write them (*Khronos 2013, "KTX
File Format Specification", version 1.1*).

Layout::

    identifier «KTX 11»\\r\\n\\x1A\\n, endianness 0x04030201
    glType glTypeSize glFormat glInternalFormat glBaseInternalFormat
    pixelWidth pixelHeight pixelDepth=0 numberOfArrayElements=0
    numberOfFaces numberOfMipmapLevels bytesOfKeyValueData          13 × u32
    key/value pairs: u32 size, key NUL value, padded to 4
    per level, largest first: u32 imageSize (bytes of one face), then each
    face's rows (each row padded to 4 bytes, GL_UNPACK_ALIGNMENT 4) and
    cubePadding to 4

Faces are in the order +X, −X, +Y, −Y, +Z, −Z, rows top first, as GL uploads
them.  Filament's cmgen stores the probe's spherical harmonics under the key
``sh`` as text: nine lines of three floats (see :mod:`lightprobe.bake`).
"""

from __future__ import annotations

import os
import struct

import numpy as np

from ..errors import LightprobeError
from .pixelformats import FORMATS
from .texture import (
    Texture,
    as_levels,
    check_chain,
    decode_level,
    pack_key_values,
    pad,
    parse_key_values,
    read_bytes,
    resolve,
    unpack,
    write_bytes,
)

IDENTIFIER = bytes([0xAB, 0x4B, 0x54, 0x58, 0x20, 0x31, 0x31, 0xBB, 0x0D, 0x0A, 0x1A, 0x0A])
_ENDIAN = 0x04030201
_HEADER = "<12s13I"


def _rows(face: np.ndarray) -> bytes:
    """One face's bytes with each row padded to 4 bytes."""
    h, w, b = face.shape
    gap = pad(w * b, 4)
    if not gap:
        return face.tobytes()
    rows = np.zeros((h, w * b + gap), np.uint8)
    rows[:, : w * b] = face.reshape(h, w * b)
    return rows.tobytes()


def write_ktx1(
    path: str | os.PathLike, levels, format: str = "rgba16f", *, metadata: dict | None = None
) -> None:
    """Write a cube map or 2D texture with its mips as KTX 1.1.

    Parameters
    ----------
    path : str or path-like
    levels : (F, H, W, C) ndarray or list of them
        Level 0 first; ``F = 6`` for a cube map.
    format : str
        A name in :data:`lightprobe.io.pixelformats.FORMATS`.
    metadata : dict, optional
        Key/value pairs (str values are stored NUL-terminated).
    """
    fmt = resolve(format)
    levels = as_levels(levels, str(path))
    faces, height, width = levels[0].shape[:3]
    internal, gl_format, gl_type = fmt.gl
    type_size = fmt.type_size
    kvd = pack_key_values(metadata or {})
    header = struct.pack(
        _HEADER,
        IDENTIFIER,
        _ENDIAN,
        gl_type,
        type_size,
        gl_format,
        internal,
        gl_format,
        width,
        height,
        0,
        0,
        faces,
        len(levels),
        len(kvd),
    )
    parts = [header, kvd]
    for k, lv in enumerate(levels):
        enc = fmt.encode(lv, f"{path} level {k}")
        face_bytes = [_rows(enc[f]) for f in range(faces)]
        parts.append(struct.pack("<I", len(face_bytes[0])))
        for fb in face_bytes:
            parts.append(fb + b"\0" * pad(len(fb), 4))
    blob = b"".join(parts)
    write_bytes(path, blob)


def read_ktx1(path: str | os.PathLike) -> Texture:
    """Read a KTX 1.1 cube map or 2D texture in one of our formats."""
    name = str(path)
    data = read_bytes(path, IDENTIFIER, "KTX 1.1")
    (_, endian, gl_type, _, gl_format, internal, _, width, height, depth, layers, faces, count,
     kv_len) = unpack(_HEADER, data, 0, name)  # fmt: skip
    if endian != _ENDIAN:
        raise LightprobeError(f"{name}: big-endian KTX files are not supported")
    fmt = next((f for f in FORMATS.values() if f.gl == (internal, gl_format, gl_type)), None)
    if fmt is None:
        raise LightprobeError(
            f"{name}: unsupported GL format (internal 0x{internal:04X}, type 0x{gl_type:04X})"
        )
    if depth > 1 or layers > 0 or faces not in (1, 6):
        raise LightprobeError(f"{name}: only 2D textures and cube maps are supported")
    height, count = max(height, 1), max(count, 1)
    check_chain(name, width, height, count)
    pos = struct.calcsize(_HEADER) + kv_len
    metadata = parse_key_values(data[pos - kv_len : pos], name)
    levels = []
    for k in range(count):
        (image_size,) = unpack("<I", data, pos, f"{name} level {k}")
        pos += 4
        h, w = max(1, height >> k), max(1, width >> k)
        row = w * fmt.texel_bytes
        if image_size != h * (row + pad(row, 4)):
            raise LightprobeError(
                f"{name} level {k}: imageSize {image_size} does not match a {w}x{h} face"
            )
        faces_px = []
        for _ in range(faces):
            chunk = data[pos : pos + image_size]
            if len(chunk) < image_size:
                raise LightprobeError(
                    f"{name} level {k}: truncated (needs bytes up to {pos + image_size}, "
                    f"the file has {len(data)})"
                )
            rows = np.frombuffer(chunk, np.uint8).reshape(h, -1)[:, :row]
            faces_px.append(decode_level(rows.tobytes(), fmt, (1, h, w), f"{name} level {k}"))
            pos += image_size + pad(image_size, 4)
        levels.append(np.concatenate(faces_px))
    return Texture(levels, fmt.name, metadata)


__all__ = ["IDENTIFIER", "read_ktx1", "write_ktx1"]
