"""The canonical frame, rotations, and the conventions of other tools.

lightprobe's frame is right-handed, +Y up, -Z forward (OpenGL, glTF).  A
direction ``d`` points from the scene toward the environment.

A :class:`Convention` says how another tool shows an environment file: how
its world axes map to ours (``axes``, by the mapping the tool's own scene
interchange uses, its glTF exporter or importer), which direction of its
world each lat-long or cube texel of a file shows (``latlong`` and ``cube``,
relative to our own formulas), and where it puts pixel ``i`` (texel centres
``(i + 0.5) / W``, edge-inclusive ``i / (W - 1)``, or corners ``i / W``).  A
map read in a convention has the frame ``axes @ latlong`` (or ``axes @
cube``), so every texel lands where the tool shows it; writing in it makes
the tool show what lightprobe shows.  OpenEXR's cube faces are not the
OpenGL table in any frame; :data:`OPENEXR_CUBE_FACES` gives them face by
face.  docs/conventions.md has the table of presets and the source of each
fact.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from .errors import LightprobeError

#: Where pixel ``i`` of ``n`` sits in ``[0, 1]``: ``"centre"`` ``(i + 0.5) / n``
#: (ours), ``"edge"`` ``i / (n - 1)`` (edge-inclusive: first and last pixel on
#: the border), ``"corner"`` ``i / n`` (pixel ``i`` at its top-left corner).
PIXEL_RULES = ("centre", "edge", "corner")


def pixel_positions(n: int, rule: str = "centre") -> np.ndarray:
    """Positions in ``[0, 1]`` of pixels ``0 .. n-1`` under a pixel rule.

    Examples
    --------
    >>> pixel_positions(4).tolist(), pixel_positions(3, "edge").tolist()
    ([0.125, 0.375, 0.625, 0.875], [0.0, 0.5, 1.0])
    """
    i = np.arange(n, dtype=np.float64)
    if rule == "centre":
        return (i + 0.5) / n
    if rule == "edge":
        return i / max(n - 1, 1)
    if rule == "corner":
        return i / n
    raise ValueError(f"unknown pixel rule {rule!r}; known: {', '.join(PIXEL_RULES)}")


def _orthogonal(name: str, what: str, m) -> np.ndarray:
    m = np.asarray(m, dtype=np.float64)
    if m.shape != (3, 3) or not np.allclose(m @ m.T, np.eye(3), atol=1e-12):
        raise ValueError(f"convention {name!r}: {what} must be orthogonal 3x3")
    return m


@dataclass(frozen=True)
class Convention:
    """How a tool's environment maps relate to lightprobe's.

    A preset answers two questions.  How do the tool's world axes map to
    ours?  ``axes``, by the mapping the tool's own scene interchange uses
    (its glTF exporter or importer), so that a scene moved between the tool
    and glTF stays put.  And which direction of the tool's world shows texel
    ``(i, j)`` of a file the tool reads?  ``latlong`` and ``cube``, written
    relative to our own formulas.  A file read with the preset therefore
    shows every texel where the tool shows it, in our frame: the map's frame
    is ``axes @ latlong`` (or ``axes @ cube``).

    Parameters
    ----------
    name : str
        Registry key.
    axes : (3, 3) ndarray
        ``d_ours = axes @ d_tool`` for a direction written in the tool's world
        axes; ``det = -1`` for left-handed tools.
    latlong : (3, 3) ndarray
        The tool's lat-long in its own axes: the texel our lat-long formula
        puts at ``d`` (at the tool's pixel positions) is shown by the tool
        along ``d_tool = latlong @ d``.
    cube : (3, 3) ndarray
        The same for cube faces: the face texel our OpenGL cube table puts at
        ``g`` is shown by the tool along ``d_tool = cube @ g`` (after the
        face re-arrangement of ``cube_faces`` tools such as OpenEXR).
    pixel_rule : (str, str)
        Lat-long pixel rule for columns and rows, each one of :data:`PIXEL_RULES`.
    cube_pixel_rule : str
        Pixel rule inside a cube face.
    cube_layout : str or None
        The on-disk cube arrangement the tool uses, when it has its own.
    cube_faces : mapping of face name to (3, 3) ndarray, or None
        Tools whose faces are not the OpenGL table in any frame: per face,
        in the tool's file order, ``F`` with ``d_tool = F @ (a, b, 1)``,
        ``a`` the column and ``b`` the row (down) of the face in ``[-1, 1]``.
    interchange : str
        Where ``axes`` comes from (the exporter or importer and its function).
    verified : str
        What the preset is tested against: the tool itself, or its formula.
    doc : str
        One line: what the tool does and where that is documented.
    """

    name: str
    axes: np.ndarray = field(default_factory=lambda: np.eye(3))
    latlong: np.ndarray = field(default_factory=lambda: np.eye(3))
    cube: np.ndarray = field(default_factory=lambda: np.eye(3))
    pixel_rule: tuple[str, str] = ("centre", "centre")
    cube_pixel_rule: str = "centre"
    cube_layout: str | None = None
    cube_faces: Mapping[str, np.ndarray] | None = None
    interchange: str = "the same axes as glTF"
    verified: str = "formula"
    doc: str = ""

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for what in ("axes", "latlong", "cube"):
            set_(self, what, _orthogonal(self.name, what, getattr(self, what)))
        if self.cube_faces is not None:
            faces = {k: np.asarray(v, dtype=np.float64) for k, v in self.cube_faces.items()}
            if len(faces) != 6 or any(f.shape != (3, 3) for f in faces.values()):
                raise ValueError(f"convention {self.name!r}: cube_faces must be six 3x3 arrays")
            set_(self, "cube_faces", faces)
        rule = tuple(self.pixel_rule)
        if len(rule) != 2 or not set(rule) | {self.cube_pixel_rule} <= set(PIXEL_RULES):
            raise ValueError(f"convention {self.name!r}: pixel rules must be in {PIXEL_RULES}")
        set_(self, "pixel_rule", rule)

    @property
    def det(self) -> float:
        """Determinant of ``axes``: +1 same handedness as ours, -1 mirrored."""
        return float(np.linalg.det(self.axes))

    @property
    def left_handed(self) -> bool:
        """True when the tool's world is mirrored relative to ours (det = -1)."""
        return self.det < 0

    @property
    def latlong_frame(self) -> np.ndarray:
        """``d_ours = latlong_frame @ d`` for the texel our lat-long formula puts at ``d``."""
        return self.axes @ self.latlong

    @property
    def cube_frame(self) -> np.ndarray:
        """``d_ours = cube_frame @ g`` for the face texel our cube table puts at ``g``."""
        return self.axes @ self.cube

    def frame(self, projection: str) -> np.ndarray:
        """The frame of a map stored in this convention: lat-long and cube
        maps by the tool's own layout, any other projection in its axes."""
        if projection == "latlong":
            return self.latlong_frame
        if projection == "cube":
            return self.cube_frame
        return self.axes

    def to_ours(self, d) -> np.ndarray:
        """Directions ``(..., 3)`` in the tool's world axes to ours."""
        return np.asarray(d, dtype=np.float64) @ self.axes.T

    def from_ours(self, d) -> np.ndarray:
        """Directions ``(..., 3)`` in our frame to the tool's world axes."""
        return np.asarray(d, dtype=np.float64) @ self.axes

    def latlong_uv(self, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """``u`` of each column and ``v`` of each row of the tool's W x H lat-long.

        Our lat-long formula at these ``(u, v)``, turned by ``latlong``, gives
        the tool's direction of each pixel.
        """
        return pixel_positions(width, self.pixel_rule[0]), pixel_positions(
            height, self.pixel_rule[1]
        )


def unit_directions(d, rows: bool = False) -> np.ndarray:
    """``d (..., 3)`` as float64 unit vectors; a clear error if not finite or zero.

    With ``rows=True`` the shape must be ``(N, 3)`` and the result is C-contiguous
    (what the kernels take).
    """
    d = np.asarray(d, dtype=np.float64)
    if (rows and d.ndim != 2) or d.ndim == 0 or d.shape[-1] != 3:
        want = "(N, 3)" if rows else "(..., 3)"
        raise LightprobeError(f"directions must have shape {want}, got shape {d.shape}.")
    if not np.isfinite(d).all():
        raise LightprobeError(
            f"directions must be finite, got {np.count_nonzero(~np.isfinite(d))} non-finite values."
        )
    norm = np.linalg.norm(d, axis=-1, keepdims=True)
    if (norm == 0.0).any():
        raise LightprobeError(
            f"directions must be non-zero, got {np.count_nonzero(norm == 0.0)} zero vectors."
        )
    return np.ascontiguousarray(d / norm)


def turn_rows(d: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``d @ m.T`` for rows ``d (N, 3)`` (each row turned by ``m (3, 3)``), as
    three scaled columns added; ``d`` itself for the identity.

    A matrix product with an inner size of 3 goes through BLAS, whose threads
    make it much slower than this on a loaded machine.

    >>> turn_rows(np.array([[1.0, 0.0, 0.0]]), rotation_matrix(yaw=90)).round(6)
    array([[ 0.,  0., -1.]])
    """
    if np.array_equal(m, np.eye(3)):
        return d
    return d[:, :1] * m[:, 0] + d[:, 1:2] * m[:, 1] + d[:, 2:] * m[:, 2]


def elevation_azimuth(d) -> tuple[float, float]:
    """Elevation and compass azimuth, degrees, of the unit direction ``d (3,)``.

    Elevation is the angle above the horizon (+Y up); azimuth is 0 toward -Z
    and 90 toward +X (clockwise seen from above), in [0, 360): the inverse of
    :func:`lightprobe.sky.sun_direction`.
    """
    x, y, z = (float(c) for c in d)
    return math.degrees(math.asin(max(-1.0, min(1.0, y)))), math.degrees(math.atan2(x, -z)) % 360


def rotation_matrix(yaw: float = 0.0, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """Rotation ``R = Ry(yaw) @ Rx(pitch) @ Rz(roll)``, angles in degrees.

    Each factor turns by the right-hand rule about +Y, +X and +Z.  Rotating an
    environment by ``R`` moves what was seen in direction ``d`` to ``R @ d``: a
    positive yaw of 90 brings the content at -Z to -X.

    Examples
    --------
    >>> import numpy as np
    >>> np.round(rotation_matrix(yaw=90) @ [0, 0, -1], 6) + 0.0
    array([-1.,  0.,  0.])
    """
    y, p, r = np.radians([yaw, pitch, roll])
    cy, sy, cp, sp, cr, sr = np.cos(y), np.sin(y), np.cos(p), np.sin(p), np.cos(r), np.sin(r)
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
    return ry @ rx @ rz


def parse_rotation(text: str) -> np.ndarray:
    """Parse ``"yaw,pitch,roll"`` (degrees; missing trailing values are 0)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if not 1 <= len(values) <= 3 or not np.all(np.isfinite(values)):
        raise LightprobeError(
            f"rotate expects yaw,pitch,roll in degrees, got {text!r}", param="rotate"
        )
    return rotation_matrix(*values)


#: OpenEXR's cube faces (ImfEnvmap.cpp, ``CubeMap::direction`` and
#: ``CubeMap::pixelPosition``), in its file order: stacked top to bottom
#: +X, -X, +Y, -Y, +Z, -Z, each N x N.  For the texel in column ``c`` and row
#: ``r`` of a face (row 0 at the face's top), ``a = 2c/(N-1) - 1`` and
#: ``b = 2r/(N-1) - 1`` (edge-inclusive) and the direction in OpenEXR's frame
#: is ``F @ (a, b, 1)``; ours is ``CONVENTIONS["openexr"].matrix @ F @ (a, b, 1)``.
#: Each face looks as seen from inside a right-handed world: +X has +Z to the
#: right, +Z has -X to the right, +Y has +Z at the top, -Y has +Z at the bottom.
OPENEXR_CUBE_FACES: dict[str, np.ndarray] = {
    "+X": np.array([[0.0, 0, 1], [0, -1, 0], [1, 0, 0]]),  # ( 1, -b,  a)
    "-X": np.array([[0.0, 0, -1], [0, -1, 0], [-1, 0, 0]]),  # (-1, -b, -a)
    "+Y": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),  # ( a,  1, -b)
    "-Y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),  # ( a, -1,  b)
    "+Z": np.array([[-1.0, 0, 0], [0, -1, 0], [0, 0, 1]]),  # (-a, -b,  1)
    "-Z": np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]]),  # ( a, -b, -1)
}


def openexr_cube_directions(n: int) -> np.ndarray:
    """Unit directions ``(6, n, n, 3)``, in OpenEXR's frame, of its cube texels.

    Faces in OpenEXR's stacking order; ``[f, r, c]`` is row ``r``, column ``c``
    of face ``f`` (image row ``f * n + r``), edge-inclusive positions.
    """
    p = 2.0 * pixel_positions(n, "edge") - 1.0 if n > 1 else np.zeros(1)
    b, a = np.meshgrid(p, p, indexing="ij")
    abc = np.stack([a, b, np.ones_like(a)], axis=-1)
    d = np.stack([abc @ f.T for f in OPENEXR_CUBE_FACES.values()])
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _m(*rows) -> np.ndarray:
    return np.array(rows, dtype=np.float64)


_ZFLIP = _m([1, 0, 0], [0, 1, 0], [0, 0, -1])
_TURN = _m([-1, 0, 0], [0, 1, 0], [0, 0, -1])  # half a turn about Y: +Z at the centre
_X_CENTRE = _m([0, 0, -1], [0, 1, 0], [1, 0, 0])  # ours turned -90 deg about Y: +X at the centre
_XFLIP = _m([-1, 0, 0], [0, 1, 0], [0, 0, 1])
_SWAP_YZ = _m([1, 0, 0], [0, 0, 1], [0, 1, 0])

CONVENTIONS: dict[str, Convention] = {
    c.name: c
    for c in (
        Convention(
            "lightprobe",
            interchange="ours: right-handed, +Y up, -Z forward (glTF's axes)",
            verified="the contract (tests written from it, not from the code)",
            doc="Right-handed, +Y up, -Z forward; texel centres.",
        ),
        Convention(
            "mitsuba",
            latlong=_TURN,
            pixel_rule=("centre", "edge"),
            interchange="Mitsuba 3's world axes are glTF's (+Y up, right-handed)",
            verified="Mitsuba 3 itself: envmap emitter eval and a mirror-sphere render",
            doc="Mitsuba 3 envmap: +Z at the centre, +X at u = 0.25; rows on the poles "
            "(v = j/(H-1)), columns at centres (src/emitters/envmap.cpp).",
        ),
        Convention(
            "blender",
            axes=_m([1, 0, 0], [0, 0, 1], [0, -1, 0]),
            latlong=_m([0, 0, -1], [-1, 0, 0], [0, 1, 0]),
            interchange="Blender's glTF exporter (io_scene_gltf2, export_y_up): "
            "(x, y, z) -> (x, z, -y)",
            verified="formula (Cycles' direction_to_equirectangular); Blender itself "
            "(bpy, Cycles) where the bpy wheel is installed",
            doc="Blender Cycles: +Z up, +X at the centre, +Y at u = 0.25 "
            "(direction_to_equirectangular, range (-2pi, pi, -pi, pi); images bottom-up).",
        ),
        Convention(
            "threejs",
            latlong=_X_CENTRE,
            cube=_XFLIP,
            cube_layout="faces",
            interchange="three.js's world axes are glTF's (GLTFLoader applies no conversion)",
            verified="three.js itself (r187 in headless chromium); formula (equirectUv)",
            doc="three.js: +X at the centre, +Z at u = 0.75 (equirectUv, flipY); "
            "CubeTexture samples (-x, y, z).",
        ),
        Convention(
            "unity",
            axes=_XFLIP,
            latlong=_m([0, 0, -1], [0, 1, 0], [-1, 0, 0]),
            interchange="UnityGLTF and glTFast negate x (SchemaExtensions."
            "CoordinateSpaceConversionScale = (-1, 1, 1))",
            verified="formula (Skybox-Panoramic.shader ToRadialCoords; D3D cube table)",
            doc="Unity: left-handed, +Y up, +Z forward; Skybox/Panoramic puts +X at the "
            "centre (ToRadialCoords); cubes sampled with world directions (D3D table).",
        ),
        Convention(
            "unreal",
            axes=_SWAP_YZ,
            latlong=_SWAP_YZ,
            pixel_rule=("corner", "corner"),
            interchange="Unreal's glTF importer and exporter (GLTF::ConvertVec3, "
            "FGLTFCoreUtilities::ConvertVector): (x, y, z) -> (x, z, y)",
            verified="formula (TextureCompressorModule.cpp long-lat cube import)",
            doc="Unreal: left-handed, +Z up, +X forward; its long-lat cube import swaps "
            "Y and Z then uses the ICT formula, pixel i at u = i/W (TextureCompressorModule).",
        ),
        Convention(
            "gltf",
            latlong=_X_CENTRE,
            interchange="glTF itself",
            verified="formula (glTF-IBL-Sampler dirToUV; KTX2 cube table); three.js itself",
            doc="Khronos glTF tools: +X at the panorama's centre, +Z at u = 0.75 "
            "(glTF-IBL-Sampler dirToUV, glTF-Sample-Viewer); cube faces as KTX2 / OpenGL.",
        ),
        Convention(
            "godot",
            latlong=_TURN,
            interchange="Godot's glTF importer keeps glTF's axes (+Y up, right-handed)",
            verified="formula (sky.glsl panorama_coords, ported line by line)",
            doc="Godot 4: PanoramaSkyMaterial samples atan(x, -z)/2pi wrapped to [0, 1), "
            "acos(y)/pi: -Z on the left edge, +Z at the centre; cubes as Vulkan's table.",
        ),
        Convention(
            "py360convert",
            axes=_ZFLIP,
            latlong=_ZFLIP,
            interchange="none (an image tool): its front F, the panorama's centre, is "
            "taken as our forward -Z, its +X right and +Y up as ours",
            verified="py360convert itself (coor2uv, e2c)",
            doc="py360convert: +Y up, +Z at the centre, +X to its right (left-handed); "
            "coor2uv reads texel centres, c2e writes an edge-inclusive grid.",
        ),
        Convention(
            "skylibs",
            cube=_ZFLIP,
            cube_layout="vcross",
            interchange="skylibs' world axes are ours (latlong2world: +Y up, -Z forward)",
            verified="skylibs itself (EnvironmentMap world coordinates)",
            doc="skylibs (envmap): our lat-long exactly; its 'cube' is the HDR Shop "
            "vertical cross, i.e. our vcross in the mirrored world z -> -z.",
        ),
        Convention(
            "hdrshop",
            cube=_ZFLIP,
            cube_layout="vcross",
            interchange="the ICT probes' world axes are ours (+Y up, -Z forward)",
            verified="formula (ICT HighResProbes page; Debevec's cross, HDR Imaging 9.4.4)",
            doc="HDR Shop / ICT light probes: lat-long = ours (vgl.ict.usc.edu/Data/"
            "HighResProbes); vertical crosses = our vcross seen in the world z -> -z.",
        ),
        Convention(
            "openexr",
            latlong=_TURN,
            cube=_TURN,
            pixel_rule=("edge", "edge"),
            cube_pixel_rule="edge",
            cube_layout="openexr",
            cube_faces=OPENEXR_CUBE_FACES,
            interchange="OpenEXR's envmap directions are +Y up, right-handed: ours",
            verified="formula (ImfEnvmap.cpp) and ILM's lat-long / cube pairs",
            doc="OpenEXR envmap attribute (ImfEnvmap.cpp): +Z at the centre, longitude "
            "decreasing to the right, x/(W-1); cube faces: OPENEXR_CUBE_FACES.",
        ),
        Convention(
            "blinn-newell",
            axes=_m([0, 1, 0], [0, 0, -1], [-1, 0, 0]),
            latlong=_m([0, 0, -1], [1, 0, 0], [0, -1, 0]),
            interchange="none (a 1976 paper): its pole -z is taken as our +Y and its "
            "phi = 0 (+x) as our forward -Z",
            verified="formula (CACM 19(10))",
            doc="Blinn & Newell 1976: polar axis z, rho = acos(-r_z), phi = atan2(r_y, r_x); "
            "taken as u = phi/2pi + 1/2, v = rho/pi, rho = 0 on the top row.",
        ),
    )
}


def get_convention(name: str) -> Convention:
    """Look up a convention preset by name (case-insensitive)."""
    try:
        return CONVENTIONS[name.lower()]
    except KeyError:
        known = ", ".join(sorted(CONVENTIONS))
        raise LightprobeError(f"unknown convention {name!r}; known: {known}") from None
