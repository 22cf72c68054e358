"""Environment maps as files: ``load`` and ``save``.

Reading decides three things: the projection (given, from OpenEXR's
``envmap`` attribute, or from the aspect ratio where that is unambiguous),
the cube layout, and the convention of the tool that wrote the file (given;
OpenEXR's own when the file carries the ``envmap`` attribute; else ours).
Writing resamples only when the map's frame or pixel rule differ from the
target convention's, then packs cube faces into the layout asked for.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..envmap import EnvMap
from ..errors import LightprobeError
from ..frames import Convention, get_convention
from ..projections import Projection, get_projection
from ..projections.cube import is_signed_permutation, reorient_cube
from .images import (
    check_finite,
    check_memory,
    half_ready,
    read_image,
    stored_dtype,
    temp_name,
    write_image,
)
from .layouts import face_paths, guess_layout, layout_to_faces
from .texture import container_of, read_texture, write_texture

#: OpenEXR stacks cube faces +X, -X, +Y, -Y, +Z, -Z top to bottom; turned
#: half a turn about Y (its convention's ``cube``, diag(-1, 1, -1)), stacked
#: face k is our face ``_EXR_FACE[k]`` mirrored left-right (see
#: OPENEXR_CUBE_FACES).
_EXR_FACE = (1, 0, 2, 3, 5, 4)

#: Projections stored as six faces, packed into the cube layouts.
_CUBES = ("cube", "isocube")


def _projection_for(kind: str, conv: Convention, **options) -> Projection:
    rule = conv.pixel_rule if kind == "latlong" else (conv.cube_pixel_rule,) * 2
    if kind in ("latlong", "cube"):
        return get_projection(kind, pixel_rule=rule)
    return get_projection(kind, **options)


def load(
    path: str | os.PathLike,
    projection: str | None = None,
    *,
    layout: str | None = None,
    convention: str | None = None,
    nonfinite: str = "error",
    basis: dict | None = None,
    max_memory: int | None = None,
    lighting: bool = False,
) -> EnvMap:
    """Read an environment map.

    Parameters
    ----------
    path : str or path-like
        An image file; for the ``faces`` layout, the base name
        (``sky.exr`` reads ``sky_px.exr`` ... ``sky_nz.exr``).
    projection : str, optional
        ``latlong``, ``cube``, ``isocube``, ``sphere``, ``angular``,
        ``octahedral`` or ``paraboloid``; guessed when omitted (never
        ``isocube``: its files look like cube maps).
    layout : str, optional
        Cube layout; guessed from the aspect ratio when omitted.
    convention : str, optional
        The convention of the tool that wrote the file (see
        :data:`lightprobe.frames.CONVENTIONS`).
    nonfinite : {'error', 'zero', 'clamp'}
        What to do with NaN, Inf and negative texels.
    basis : dict, optional
        ``forward`` and ``up`` for sphere and angular maps.
    max_memory : int, optional
        Bytes a decoded file may take, checked before decoding
        (:func:`~lightprobe.io.images.read_image`).
    lighting : bool
        The map will light something (prefilter, irradiance, SH, render,
        bake, an HDR output): an 8-bit file (PNG, JPEG) then gets one
        :class:`~lightprobe.errors.LightprobeWarning`, as its range stops at
        1.0 where a sky's sun is thousands of times brighter.

    Returns
    -------
    EnvMap
    """
    p = Path(path)
    if layout == "faces" or (layout is None and not p.exists() and face_paths(p)[0].exists()):
        paths = _faces_exist(p)
        faces = np.stack([_read(f, nonfinite, max_memory) for f in paths])
        if lighting and paths[0].suffix.lower() in LDR_SUFFIXES:
            warn_ldr(p)
        conv = get_convention(convention or "lightprobe")
        kind = get_projection(projection).name if projection else "cube"
        if kind not in _CUBES:
            raise LightprobeError(f"{p}: the faces layout holds a cube or isocube, not {kind}")
        proj = _projection_for(kind, conv)
        return EnvMap(faces, proj, conv.frame(proj.name))
    if container_of(p):  # a GPU texture: level 0, a cube or a 2D map
        tex = read_texture(p, max_memory=max_memory)
        if lighting and tex.format == "rgba8srgb":
            warn_ldr(p)
        pixels = check_finite(tex.levels[0], nonfinite, name=str(p))
        if tex.cube:
            conv = get_convention(convention or "lightprobe")
            proj = _projection_for("cube", conv)
            return EnvMap(pixels, proj, conv.frame(proj.name))
        pixels, envmap = pixels[0], None
    else:
        img = read_image(p, max_memory=max_memory)
        if lighting and img.format in LDR_FORMATS:
            warn_ldr(p)
        pixels = check_finite(img.pixels, nonfinite, name=str(p))
        envmap = img.attributes.get("envmap")
    h, w = pixels.shape[:2]
    conv = get_convention(convention or ("openexr" if envmap else "lightprobe"))
    kind = projection or envmap or _guess(p, h, w, layout)
    kind = get_projection(kind).name
    if kind in _CUBES:
        if layout is None and conv.cube_faces is not None and w * 6 == h:
            layout = "openexr"
        layout = layout or guess_layout(h, w)
        if layout is None:
            raise LightprobeError(
                f"{p}: cannot tell how the faces of a {w}x{h} cube image are arranged; "
                "give its layout",
                param="layout",
            )
        if layout == "openexr":
            faces = _openexr_stack(pixels, p)
        else:
            faces = _unpack(pixels, layout, p)
        proj = _projection_for(kind, conv)
        return EnvMap(faces, proj, conv.frame(proj.name))
    proj = _projection_for(kind, conv, **(basis or {}))
    try:
        proj.check_shape((1, h, w))
    except LightprobeError as e:
        raise LightprobeError(f"{p}: {e}") from None
    return EnvMap(pixels[None], proj, conv.frame(proj.name))


#: Files whose values stop at 1.0 (OpenImageIO's format names, and suffixes).
LDR_FORMATS = ("png", "jpeg", "bmp", "gif", "targa")
LDR_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".gif", ".tga")


def warn_ldr(path) -> None:
    """The one warning that an 8-bit file used as lighting is clipped at 1.0."""
    import warnings

    from ..errors import LightprobeWarning

    warnings.warn(
        f"{path}: an 8-bit image holds values up to 1.0 only, so bright light (a sun, "
        "lamps) is clipped and the lighting is too dim and flat; use an HDR file "
        "(.exr, .hdr) for lighting",
        LightprobeWarning,
        stacklevel=3,
    )


def _read(path: Path, nonfinite: str, max_memory: int | None = None) -> np.ndarray:
    return check_finite(read_image(path, max_memory=max_memory).pixels, nonfinite, name=str(path))


def _faces_exist(p: Path) -> list[Path]:
    paths = face_paths(p)
    missing = [str(f) for f in paths if not f.exists()]
    if missing:
        raise LightprobeError(
            f"{p}: the faces layout needs six files; missing {', '.join(missing)}"
        )
    return paths


def _guess(p: Path, h: int, w: int, layout: str | None) -> str:
    if layout is not None or guess_layout(h, w) is not None:
        return "cube"
    if w == 2 * h:
        return "latlong"
    if w == h:
        raise LightprobeError(
            f"{p}: a square {w}x{h} image could be a sphere, angular or octahedral map; "
            "say which with projection",
            param="projection",
        )
    raise LightprobeError(
        f"{p}: cannot tell how a {w}x{h} image maps directions (2:1 is lat-long; 4:3, 3:4, "
        "6:1 and 1:6 are cube layouts); say which with projection",
        param="projection",
    )


def _unpack(pixels: np.ndarray, layout: str, p: Path) -> np.ndarray:
    try:
        return layout_to_faces(pixels, layout)
    except LightprobeError as e:
        raise LightprobeError(f"{p}: {e}") from None


def _openexr_stack(pixels: np.ndarray, p: Path) -> np.ndarray:
    h, w = pixels.shape[:2]
    if h != 6 * w:
        raise LightprobeError(f"{p}: an OpenEXR cube is six square faces stacked, not {w}x{h}")
    return _swap_openexr(pixels.reshape(6, w, w, -1))


def _swap_openexr(faces: np.ndarray) -> np.ndarray:
    """OpenEXR's stacked faces to ours, or back: the face permutation and the
    left-right mirror are both their own inverses."""
    return faces[list(_EXR_FACE), :, ::-1]


def cube_layout(layout: str | None, convention: str | None) -> str:
    """The layout :func:`save` packs a cube map into: ``layout``, else the
    convention's, else ``hcross``."""
    return layout or get_convention(convention or "lightprobe").cube_layout or "hcross"


def save(
    env: EnvMap,
    path: str | os.PathLike,
    *,
    layout: str | None = None,
    convention: str | None = None,
    exposure: float = 0.0,
    tonemap: str = "aces",
    dtype: str | None = None,
    max_memory: int | None = None,
    format: str | None = None,
    mips: str | list[EnvMap] | None = None,
) -> list[Path]:
    """Write an environment map; returns the files written.

    The map is resampled first only if its frame or pixel rule differ from
    the convention's.  Cube maps are packed into ``layout`` (default: the
    convention's, else ``hcross``); ``faces`` writes six files.  LDR outputs
    (.png, .jpg) get ``exposure`` stops, the ``tonemap`` and the sRGB curve.

    ``.ktx2``, ``.ktx`` and ``.dds`` write a GPU texture (a cube map, or a 2D
    texture of any other projection) in the pixel ``format``
    (:data:`lightprobe.io.pixelformats.FORMATS`, default ``rgba16f``), with
    ``mips``: None (level 0 only), ``'box'`` (each level the 2×2 average of
    the one above, down to 1×1) or the further levels as EnvMaps (a
    prefiltered chain, each half the size of the one above).
    """
    conv = get_convention(convention or "lightprobe")
    kind = env.projection.name
    if layout is not None and kind not in _CUBES:
        raise LightprobeError(f"{path}: layout {layout!r} is for cube maps, not a {kind} map")
    check_memory(2 * env.faces.nbytes, max_memory, what=f"writing {path}")
    env = _in_convention(env, conv)
    if container_of(path):
        if layout is not None:
            raise LightprobeError(
                f"{path}: a GPU texture stores a cube's six faces as they are; layout is for "
                "image files",
                param="layout",
            )
        return [_save_texture(env, path, conv, format or "rgba16f", mips)]
    if format is not None or mips is not None:
        raise LightprobeError(
            f"{path}: format and mips are for .ktx2, .ktx and .dds outputs",
            param=("format", "mips"),
        )
    attrs = {"envmap": kind} if conv.name == "openexr" and kind in ("latlong", "cube") else None
    if kind not in _CUBES:
        write_image(
            path, env.pixels, exposure=exposure, tonemap=tonemap, dtype=dtype, attributes=attrs
        )
        return [Path(path)]
    layout = cube_layout(layout, conv.name)
    if conv.cube_faces is not None and layout == "openexr":
        stack = _swap_openexr(env.faces)
        image = stack.reshape(-1, *stack.shape[2:])
    elif layout == "faces":
        return _write_faces(env, face_paths(path), exposure=exposure, tonemap=tonemap, dtype=dtype)
    else:
        faces = env.faces
        if stored_dtype(path, dtype) == "half":
            # Clamped here, so a warning names the caller; write_image casts
            # the faces (never a cross's empty cells) as it packs them.
            faces = half_ready(faces, str(path), stacklevel=3)
        write_image(path, faces, exposure=exposure, tonemap=tonemap, dtype=dtype,
                    attributes=attrs, layout=layout)  # fmt: skip
        return [Path(path)]
    write_image(path, image, exposure=exposure, tonemap=tonemap, dtype=dtype, attributes=attrs)
    return [Path(path)]


def _in_convention(env: EnvMap, conv: Convention) -> EnvMap:
    """``env`` in the projection, pixel rule and frame ``conv`` stores; a cube's
    faces only move where the frames differ by a signed permutation."""
    kind = env.projection.name
    target = _projection_for(kind, conv) if kind in ("latlong", "cube") else env.projection
    frame = conv.frame(target.name)
    turn = env.frame.T @ frame  # the target's stored directions in the map's own
    # (The isocube's warp shares the cube face's symmetries: texels move alike.)
    if kind in _CUBES and target == env.projection and is_signed_permutation(turn):
        return EnvMap(reorient_cube(env.faces, turn), target, frame)  # texels move, exactly
    if target != env.projection or not np.allclose(frame, env.frame):
        return env.to(target, env.size, frame=frame)
    return env


def _save_texture(env: EnvMap, path, conv: Convention, format: str, mips) -> Path:
    """``env`` (in ``conv``'s frame) and its chain as the GPU container of ``path``."""
    levels = [env.faces]
    if isinstance(mips, str):
        if mips != "box":
            raise LightprobeError(f"mips must be 'box' or a list of levels, got {mips!r}",
                                  param="mips")  # fmt: skip
        while max(levels[-1].shape[1:3]) > 1:
            levels.append(np.stack([_box_half(face) for face in levels[-1]]))
    elif mips is not None:
        for k, m in enumerate(mips, 1):
            lv = _in_convention(m, conv).faces
            want = tuple(max(n >> k, 1) for n in env.faces.shape[1:3])
            if lv.shape[0] != env.faces.shape[0] or lv.shape[1:3] != want:
                raise LightprobeError(
                    f"{path}: mip level {k} must have {env.faces.shape[0]} faces of "
                    f"{want[1]}x{want[0]}, got {lv.shape}",
                    param="mips",
                )
            levels.append(lv)
    write_texture(path, levels, format)
    return Path(path)


def save_cube_mips(levels: list[np.ndarray], path: str | os.PathLike, dtype: str = "half") -> Path:
    """A cube map and its MIP chain as one OpenEXR file (``envmap`` = cube).

    Each level is our ``(6, n, n, C)`` faces, stored as OpenEXR stores cube
    maps (faces stacked +X, −X, +Y, −Y, +Z, −Z top to bottom, in its own
    orientation: ``OPENEXR_CUBE_FACES``, directions in OpenEXR's frame,
    which is ours), tiled and mip-mapped, so ``load(path)`` reads level 0
    back as our faces and OpenImageIO's texture system can use the chain
    directly.  OpenEXR requires every level down to
    1x1: levels below the ones given are 2x2 box averages of the last.
    """
    turn = get_convention("openexr").cube_frame
    stacks = [_swap_openexr(reorient_cube(np.asarray(lv, np.float32), turn)) for lv in levels]
    images = [st.reshape(-1, *st.shape[2:]) for st in stacks]
    while max(images[-1].shape[:2]) > 1:  # OpenEXR needs the chain down to 1x1
        images.append(_box_half(images[-1]))
    write_image(path, images[0], dtype=dtype, attributes={"envmap": "cube"}, mips=images[1:])
    return Path(path)


def _box_half(img: np.ndarray) -> np.ndarray:
    """The next OpenEXR MIP level (sizes rounded down): 2x2 box averages; a
    single row or column is averaged along the other axis only.  Only the
    levels below the chain a caller gives are made this way."""
    h, w = img.shape[:2]
    h2, w2 = max(h // 2, 1), max(w // 2, 1)
    sy, sx = (2 if h > 1 else 1), (2 if w > 1 else 1)
    x = img[: h2 * sy, : w2 * sx]
    return x.reshape(h2, sy, w2, sx, -1).mean(axis=(1, 3)).astype(np.float32)


def _write_faces(env: EnvMap, paths: list[Path], **options) -> list[Path]:
    """Six files, all or none: each is written under a temporary name first."""
    tmps = [temp_name(p) for p in paths]
    try:
        for f, tmp in enumerate(tmps):
            write_image(tmp, env.faces[f], **options)
        for p in paths:
            if p.is_dir():
                raise LightprobeError(f"{p}: is a directory")
        for tmp, p in zip(tmps, paths, strict=True):
            os.replace(tmp, p)
    finally:
        for tmp in tmps:
            tmp.unlink(missing_ok=True)
    return paths


__all__ = ["load", "save", "save_cube_mips"]
