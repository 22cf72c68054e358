"""Convention presets against each tool's published formula or the tool itself.

Our own formulas are written out here from the README's Conventions, independently
of any lightprobe module, so that a preset is checked against the contract and
not against the code that uses it.  Each tool's formula is transcribed from
the source cited next to it (docs/conventions.md has the same citations).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from lightprobe.errors import LightprobeError
from lightprobe.frames import (
    CONVENTIONS,
    OPENEXR_CUBE_FACES,
    Convention,
    elevation_azimuth,
    get_convention,
    openexr_cube_directions,
    parse_rotation,
    pixel_positions,
    rotation_matrix,
    unit_directions,
)

PI = math.pi
DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

# --------------------------------------------------------------------------
# Our conventions, from the README's Conventions (written out, not imported).


def ours_latlong(u, v):
    """The README: phi = 2pi(u - 1/2), theta = pi v, d = (sin t sin p, cos t, -sin t cos p)."""
    phi = 2 * PI * (np.asarray(u, float) - 0.5)
    theta = PI * np.asarray(v, float)
    return np.stack(
        [np.sin(theta) * np.sin(phi), np.cos(theta), -np.sin(theta) * np.cos(phi)], axis=-1
    )


def ours_grid(w, h):
    """Our direction of every texel centre of a W x H lat-long, (H, W, 3)."""
    u = (np.arange(w) + 0.5) / w
    v = (np.arange(h) + 0.5) / h
    uu, vv = np.meshgrid(u, v)
    return ours_latlong(uu, vv), uu, vv


# The README's cube table: face -> (major axis index, sign, sc, tc) with sc, tc
# given as (axis, sign) of the direction component.
GL_TABLE = {
    0: (0, +1, (2, -1), (1, -1)),  # +X: sc = -z, tc = -y
    1: (0, -1, (2, +1), (1, -1)),  # -X: sc = +z, tc = -y
    2: (1, +1, (0, +1), (2, +1)),  # +Y: sc = +x, tc = +z
    3: (1, -1, (0, +1), (2, -1)),  # -Y: sc = +x, tc = -z
    4: (2, +1, (0, +1), (1, -1)),  # +Z: sc = +x, tc = -y
    5: (2, -1, (0, -1), (1, -1)),  # -Z: sc = -x, tc = -y
}


def gl_face_dir(face, s, t):
    """Our cube: face texel at column s, row t in [0, 1] -> unit direction."""
    face, s, t = np.broadcast_arrays(np.asarray(face), np.asarray(s, float), np.asarray(t, float))
    d = np.zeros(s.shape + (3,))
    for f, (axis, sign, (sa, ss), (ta, ts)) in GL_TABLE.items():
        m = face == f
        d[m, axis] = sign
        d[m, sa] = ss * (2 * s[m] - 1)  # sc/|ma| = 2s - 1
        d[m, ta] = ts * (2 * t[m] - 1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def gl_lookup(d):
    """Our cube: direction -> (face, s, t) by the major-axis selection table."""
    d = np.asarray(d, float)
    axis = np.argmax(np.abs(d), axis=-1)
    ma = np.take_along_axis(d, axis[..., None], -1)[..., 0]
    face = 2 * axis + (ma < 0)
    s = np.empty(d.shape[:-1])
    t = np.empty(d.shape[:-1])
    for f, (_, _, (sa, ss), (ta, ts)) in GL_TABLE.items():
        m = face == f
        s[m] = (ss * d[m][:, sa] / np.abs(ma[m]) + 1) / 2
        t[m] = (ts * d[m][:, ta] / np.abs(ma[m]) + 1) / 2
    return face, s, t


# The README's vcross: 3x4 cells, rows +Y / -X +Z +X / -Y / -Z (rotated 180), middle column.
VCROSS = {(0, 1): (2, False), (1, 0): (1, False), (1, 1): (4, False), (1, 2): (0, False)}
VCROSS |= {(2, 1): (3, False), (3, 1): (5, True)}


def ours_vcross(n):
    """Our reading of a 3n x 4n vertical cross: direction (4n, 3n, 3) and valid mask."""
    d = np.zeros((4 * n, 3 * n, 3))
    valid = np.zeros((4 * n, 3 * n), bool)
    p = (np.arange(n) + 0.5) / n
    ss, tt = np.meshgrid(p, p)
    for (row, col), (face, rotated) in VCROSS.items():
        s, t = (1 - ss, 1 - tt) if rotated else (ss, tt)
        d[row * n : (row + 1) * n, col * n : (col + 1) * n] = gl_face_dir(face, s, t)
        valid[row * n : (row + 1) * n, col * n : (col + 1) * n] = True
    return d, valid


def unit(d):
    d = np.asarray(d, float)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def apply(m, d):
    return np.asarray(d, float) @ np.asarray(m).T


def file_dir(conv, d_tool):
    """Where our lat-long formula puts the texel the tool shows along ``d_tool``."""
    return apply(conv.latlong.T, d_tool)


def tool_dir(conv, d):
    """The tool's direction of the lat-long texel our formula puts at ``d``."""
    return apply(conv.latlong, d)


def assert_dirs(a, b, atol=1e-9):
    np.testing.assert_allclose(unit(a), unit(b), atol=atol)


W, H = 48, 24  # small, non-square, even: exercises every formula at many pixels

# --------------------------------------------------------------------------
# The registry and the matrices themselves.

EXPECTED_DET = {
    "lightprobe": 1,
    "mitsuba": 1,
    "blender": 1,
    "threejs": 1,
    "unity": -1,
    "unreal": -1,
    "gltf": 1,
    "godot": 1,
    "py360convert": -1,
    "skylibs": 1,
    "hdrshop": 1,
    "openexr": 1,
    "blinn-newell": 1,
}


def test_all_presets_present():
    assert set(CONVENTIONS) == set(EXPECTED_DET)
    for name, conv in CONVENTIONS.items():
        assert conv.name == name and conv.doc


@pytest.mark.parametrize("name", sorted(EXPECTED_DET))
def test_matrix_orthogonal_with_expected_det(name):
    conv = CONVENTIONS[name]
    for m in (conv.axes, conv.latlong, conv.cube):
        np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
        assert set(np.unique(np.round(m, 12))) <= {-1.0, 0.0, 1.0}  # signed permutations
    assert round(conv.det) == EXPECTED_DET[name]
    assert conv.left_handed == (EXPECTED_DET[name] < 0)
    d = np.random.default_rng(0).normal(size=(10, 3))
    np.testing.assert_allclose(conv.from_ours(conv.to_ours(d)), d, atol=1e-12)


# Each tool's world axes in ours, by the mapping its own scene interchange uses
# (columns: where the tool's +X, +Y, +Z go).
INTERCHANGE = {
    # glTF 2.0 spec, "Coordinate System and Units": +Y up, right-handed; three.js's
    # GLTFLoader and Mitsuba 3 use glTF's axes unchanged
    "lightprobe": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "gltf": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "threejs": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "mitsuba": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    # Godot's GLTFDocument converts no axes
    "godot": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    # Blender io_scene_gltf2 (export_y_up, the default): (x, y, z) -> (x, z, -y)
    "blender": ((1, 0, 0), (0, 0, -1), (0, 1, 0)),
    # UnityGLTF SchemaExtensions.CoordinateSpaceConversionScale = (-1, 1, 1); glTFast
    # negates x too
    "unity": ((-1, 0, 0), (0, 1, 0), (0, 0, 1)),
    # Unreal GLTFImporter GLTF::ConvertVec3 and GLTFExporter FGLTFCoreUtilities::
    # ConvertVector: {X, Z, Y} both ways
    "unreal": ((1, 0, 0), (0, 0, 1), (0, 1, 0)),
}


@pytest.mark.parametrize("name", sorted(INTERCHANGE))
def test_axes_follow_each_tools_interchange(name):
    conv = CONVENTIONS[name]
    np.testing.assert_array_equal(conv.to_ours(np.eye(3)), INTERCHANGE[name])
    # a scene moved by the interchange and its environment read with the preset turn
    # together: a point and a direction of the tool's world land on the same place of ours
    p = np.array([0.3, -1.2, 2.0])
    np.testing.assert_allclose(conv.to_ours(p), np.array(INTERCHANGE[name]).T @ p)


def test_frames_and_faces():
    for conv in CONVENTIONS.values():
        np.testing.assert_array_equal(conv.latlong_frame, conv.axes @ conv.latlong)
        np.testing.assert_array_equal(conv.cube_frame, conv.axes @ conv.cube)
        assert conv.frame("latlong") is not None and conv.interchange and conv.verified
        np.testing.assert_array_equal(conv.frame("sphere"), conv.axes)
    assert list(CONVENTIONS["openexr"].cube_faces) == ["+X", "-X", "+Y", "-Y", "+Z", "-Z"]
    assert round(np.linalg.det(CONVENTIONS["threejs"].cube_frame)) == -1
    assert round(np.linalg.det(CONVENTIONS["hdrshop"].cube_frame)) == -1


def test_convention_validation():
    with pytest.raises(ValueError, match="orthogonal"):
        Convention("bad", np.diag([1.0, 2.0, 1.0]))
    with pytest.raises(ValueError, match="orthogonal"):
        Convention("bad", cube=np.ones((3, 3)))
    with pytest.raises(ValueError, match="pixel rule"):
        Convention("bad", pixel_rule=("centre", "middle"))
    with pytest.raises(ValueError, match="cube_faces"):
        Convention("bad", cube_faces={"+X": np.eye(3)})
    c = Convention("edgy", pixel_rule=["edge", "edge"], cube_pixel_rule="edge")
    assert c.pixel_rule == ("edge", "edge") and c.cube_pixel_rule == "edge"
    plain = Convention("plain")
    assert plain.pixel_rule == ("centre", "centre") and plain.cube_pixel_rule == "centre"
    np.testing.assert_array_equal(plain.latlong_frame, np.eye(3))


def test_get_convention():
    assert get_convention("Mitsuba") is CONVENTIONS["mitsuba"]
    assert get_convention("BLINN-NEWELL") is CONVENTIONS["blinn-newell"]
    with pytest.raises(LightprobeError, match="unknown convention 'maya'.*known: blender"):
        get_convention("maya")


def test_pixel_positions():
    np.testing.assert_allclose(pixel_positions(4), [0.125, 0.375, 0.625, 0.875])
    np.testing.assert_allclose(pixel_positions(5, "edge"), [0, 0.25, 0.5, 0.75, 1])
    np.testing.assert_allclose(pixel_positions(4, "corner"), [0, 0.25, 0.5, 0.75])
    np.testing.assert_allclose(pixel_positions(1, "edge"), [0])
    with pytest.raises(ValueError):
        pixel_positions(4, "middle")
    u, v = CONVENTIONS["mitsuba"].latlong_uv(8, 5)
    np.testing.assert_allclose(u, (np.arange(8) + 0.5) / 8)
    np.testing.assert_allclose(v, np.arange(5) / 4)


# --------------------------------------------------------------------------
# Mitsuba 3: src/emitters/envmap.cpp (mitsuba-renderer/mitsuba3).


def mitsuba_uv_to_direction(u, v):
    # uv_to_direction: theta = v pi, phi = u 2pi, (sin phi sin theta, cos theta, -cos phi sin theta)
    theta, phi = v * PI, u * 2 * PI
    return np.stack([np.sin(phi) * np.sin(theta), np.cos(theta), -np.cos(phi) * np.sin(theta)], -1)


def mitsuba_direction_to_pixel(d, w, h):
    # direction_to_uv: (atan2(x, -z) / 2pi, acos(y) / pi); eval_spectrum: uv.x -= half_texel
    # (= 0.5 / W), uv -= floor(uv), uv *= res - 1 with res = (W + 1, H) (one wrap column added).
    u = np.arctan2(d[..., 0], -d[..., 2]) / (2 * PI)
    v = np.arccos(np.clip(d[..., 1], -1, 1)) / PI
    u = u - 0.5 / w
    u = u - np.floor(u)
    return u * w, v * (h - 1)


def test_mitsuba_latlong():
    conv = CONVENTIONS["mitsuba"]
    u, v = conv.latlong_uv(W, H)
    uu, vv = np.meshgrid(u, v)
    assert_dirs(file_dir(conv, mitsuba_uv_to_direction(uu, vv)), ours_latlong(uu, vv))
    # the pixel rule: our direction of pixel (i, j) lands on Mitsuba's texel (i, j)
    x, y = mitsuba_direction_to_pixel(tool_dir(conv, ours_latlong(uu, vv)), W, H)
    jj, ii = np.mgrid[0:H, 0:W]
    dx = np.mod(x - ii + W / 2, W) - W / 2
    np.testing.assert_allclose(dx[1:-1], 0, atol=1e-9)  # rows 0 and H-1 sit on the poles
    np.testing.assert_allclose(y, jj, atol=1e-9)
    # the README's fact: +Z at the centre, row 0 on the +Y pole
    np.testing.assert_allclose(mitsuba_uv_to_direction(0.5, 0.5), [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(mitsuba_uv_to_direction(0.3, 0.0), [0, 1, 0], atol=1e-12)


# --------------------------------------------------------------------------
# Blender Cycles: intern/cycles/kernel/camera/projection.h,
# direction_to_equirectangular = ..._range(dir, (-2pi, pi, -pi, pi));
# equirectangular_range_to_direction: phi = range.x u + range.y, theta = range.z v + range.w,
# spherical_to_direction(theta, phi) = (sin t cos p, sin t sin p, cos t).  Cycles loads
# images bottom-up (intern/cycles/scene/image_oiio.cpp, oiio_load_pixels reads with a
# negative scanline stride), so v = 0 is the file's last row; texels at centres.

BLENDER_RANGE = (-2 * PI, PI, -PI, PI)


def blender_uv_to_direction(u, v):
    rx, ry, rz, rw = BLENDER_RANGE
    phi, theta = rx * u + ry, rz * v + rw
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)


def blender_direction_to_uv(d):
    rx, ry, rz, rw = BLENDER_RANGE
    u = (np.arctan2(d[..., 1], d[..., 0]) - ry) / rx
    v = (np.arccos(np.clip(d[..., 2] / np.linalg.norm(d, axis=-1), -1, 1)) - rw) / rz
    return u, v


def test_blender_latlong():
    conv = CONVENTIONS["blender"]
    ours, uu, vv = ours_grid(W, H)
    # file row j (top-down) is Blender's row H-1-j counted from the bottom
    jb = H - 1 - np.mgrid[0:H, 0:W][0]
    v_blender = (jb + 0.5) / H
    assert_dirs(file_dir(conv, blender_uv_to_direction(uu, v_blender)), ours)
    u2, v2 = blender_direction_to_uv(tool_dir(conv, ours))
    np.testing.assert_allclose(np.mod(u2 - uu + 0.5, 1) - 0.5, 0, atol=1e-9)
    np.testing.assert_allclose(v2, v_blender, atol=1e-9)
    # Z up: the top row of the file is +Z; the centre column is +X, u = 0.25 is +Y
    np.testing.assert_allclose(blender_uv_to_direction(0.5, 0.5), [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(blender_uv_to_direction(0.25, 0.5), [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(blender_uv_to_direction(0.7, 1.0), [0, 0, 1], atol=1e-12)


# --------------------------------------------------------------------------
# three.js: src/renderers/shaders/ShaderChunk/common.glsl.js equirectUv:
#   u = atan(dir.z, dir.x) / 2pi + 0.5, v = asin(dir.y) / pi + 0.5;
# examples/jsm/loaders/HDRLoader.js (RGBELoader) sets texture.flipY = true, so the file's
# top row is at v = 1.  envmap_fragment.glsl.js samples a CubeTexture at
# vec3(flipEnvMap * r.x, r.yz) with flipEnvMap = -1 unless it is a render target.


def threejs_equirect_uv(d):
    u = np.arctan2(d[..., 2], d[..., 0]) / (2 * PI) + 0.5
    v = np.arcsin(np.clip(d[..., 1], -1, 1)) / PI + 0.5
    return u, v


def test_threejs_latlong():
    conv = CONVENTIONS["threejs"]
    ours, uu, vv = ours_grid(W, H)
    u3, v3 = threejs_equirect_uv(tool_dir(conv, ours))
    np.testing.assert_allclose(np.mod(u3 - uu + 0.5, 1) - 0.5, 0, atol=1e-9)
    np.testing.assert_allclose(v3, 1 - vv, atol=1e-9)  # flipY: file row j at v = 1 - (j+.5)/H
    # its lat-long centre is +X
    np.testing.assert_allclose(threejs_equirect_uv(np.array([1.0, 0, 0])), (0.5, 0.5))


def test_threejs_cube_texture_flips_x():
    conv = CONVENTIONS["threejs"]
    t = unit(np.random.default_rng(1).normal(size=(2000, 3)))  # three.js world directions
    # textureCube(envMap, vec3(-t.x, t.y, t.z)): which texel of which face is read
    face, s, tt = gl_lookup(t * [-1, 1, 1])
    g = gl_face_dir(face, s, tt)  # what our cube reader says that texel is
    # the same three.js direction in its lat-long form maps to ours by `matrix`
    assert_dirs(apply(conv.cube, g), t)  # in three.js's world, which is ours
    assert not np.allclose(g, t)  # the x flip matters
    np.testing.assert_array_equal(conv.axes, np.eye(3))


# --------------------------------------------------------------------------
# Unity: DefaultResourcesExtra/Skybox-Panoramic.shader ToRadialCoords:
#   latitude = acos(y), longitude = atan2(z, x), uv = (0.5, 1) - (lon / 2pi, lat / pi),
# with o.texcoord = the skybox vertex = the world direction; Unity's v = 0 is the bottom row.


def unity_radial_coords(d):
    lat = np.arccos(np.clip(d[..., 1], -1, 1))
    lon = np.arctan2(d[..., 2], d[..., 0])
    return 0.5 - lon * (0.5 / PI), 1.0 - lat / PI


def test_unity_latlong():
    conv = CONVENTIONS["unity"]
    ours, uu, vv = ours_grid(W, H)
    uu_, vu = unity_radial_coords(tool_dir(conv, ours))
    np.testing.assert_allclose(np.mod(uu_ - uu + 0.5, 1) - 0.5, 0, atol=1e-9)
    np.testing.assert_allclose(vu, 1 - vv, atol=1e-9)
    assert conv.det == pytest.approx(-1)  # left-handed: +Y up, +Z forward, +X right
    # Unity's +Z (forward) appears a quarter turn left of the image centre (+X)
    np.testing.assert_allclose(unity_radial_coords(np.array([0.0, 0, 1])), (0.25, 0.5))


# --------------------------------------------------------------------------
# Unreal: Engine/Source/Developer/TextureCompressor/Private/TextureCompressorModule.cpp.
# Cube texel (x, y) of face k: DirectionSS = ((x+.5)/N*2-1, (y+.5)/N*2-1, 1); Ret = the D3D
# face table; DirectionWS = (Ret.X, Ret.Z, Ret.Y) ("the Unreal way, z and y are flipped");
# LookupLongLat: X = (1 + atan2(D.X, -D.Z)/pi)/2 * SizeX, Y = acos(D.Y)/pi * SizeY, and
# LookupFiltered bilerps texels int(X) and int(X)+1, so texel i sits at X = i.
# Cubes are sampled with Unreal (Z-up) world vectors, so the world direction is Ret.

UNREAL_SIDE = {
    0: lambda x, y, z: (+z, -y, -x),
    1: lambda x, y, z: (-z, -y, +x),
    2: lambda x, y, z: (+x, +z, +y),
    3: lambda x, y, z: (+x, -z, -y),
    4: lambda x, y, z: (+x, -y, +z),
    5: lambda x, y, z: (-x, -y, -z),
}


def unreal_longlat_xy(d_ws, size_x, size_y):
    dx, dy, dz = d_ws[..., 0], d_ws[..., 1], d_ws[..., 2]
    x = (1 + np.arctan2(dx, -dz) / PI) / 2 * size_x
    y = np.arccos(np.clip(dy, -1, 1)) / PI * size_y
    return x, y


def test_unreal_latlong():
    conv = CONVENTIONS["unreal"]
    u, v = conv.latlong_uv(W, H)
    uu, vv = np.meshgrid(u, v)
    world = tool_dir(conv, ours_latlong(uu, vv))  # Unreal world direction (Z up)
    d_ws = world[..., [0, 2, 1]]  # (X, Z, Y)
    x, y = unreal_longlat_xy(d_ws, W, H)
    jj, ii = np.mgrid[0:H, 0:W]
    dx = np.mod(x - ii + W / 2, W) - W / 2
    np.testing.assert_allclose(dx[1:], 0, atol=1e-9)  # row 0 sits on the pole
    np.testing.assert_allclose(y, jj, atol=1e-9)


def test_unreal_cube_import():
    conv = CONVENTIONS["unreal"]
    n, size_x, size_y = 8, 64, 32
    p = pixel_positions(n, conv.cube_pixel_rule)
    ss, tt = np.meshgrid(p, p)
    for face, side in UNREAL_SIDE.items():
        ret = unit(np.stack(side(2 * ss - 1, 2 * tt - 1, np.ones_like(ss)), -1))
        # the D3D table Unreal writes is our (OpenGL) table, in Unreal's own axes
        assert_dirs(ret, gl_face_dir(face, ss, tt))
        x, y = unreal_longlat_xy(ret[..., [0, 2, 1]], size_x, size_y)
        # the long-lat texel this cube texel copies, read with our formula at Unreal's
        # pixel rule (texel i at X = i, i.e. u = X / SizeX), shows the cube texel's direction
        assert_dirs(
            apply(conv.cube, gl_face_dir(face, ss, tt)),
            tool_dir(conv, ours_latlong(x / size_x, y / size_y)),
        )


# --------------------------------------------------------------------------
# glTF 2.0 spec, "Coordinate System and Units": right-handed, +Y up, front of an asset
# faces +Z (so a camera looking at it looks along -Z with +X to its right): our axes.
# KHR_lights_environment: cube faces as the KTX2 spec, i.e. the OpenGL/Vulkan table.


def gltf_ibl_sampler_dir_to_uv(d):
    # glTF-IBL-Sampler, lib/shaders/filter.frag and glTF-Sample-Viewer's panorama_to_cubemap
    # dirToUV: (0.5 + 0.5 atan(z, x) / pi, 1 - acos(y) / pi); the panorama is shown with its
    # file's top row at +Y (v = 1 there, the texture uploaded bottom-up as three.js does)
    u = 0.5 + 0.5 * np.arctan2(d[..., 2], d[..., 0]) / PI
    v = 1 - np.arccos(np.clip(d[..., 1], -1, 1)) / PI
    return u, v


def test_gltf():
    conv = CONVENTIONS["gltf"]
    np.testing.assert_array_equal(conv.axes, np.eye(3))
    np.testing.assert_array_equal(conv.cube, np.eye(3))  # KTX2: the OpenGL / Vulkan table
    ours, uu, vv = ours_grid(W, H)
    ug, vg = gltf_ibl_sampler_dir_to_uv(tool_dir(conv, ours))
    np.testing.assert_allclose(np.mod(ug - uu + 0.5, 1) - 0.5, 0, atol=1e-9)
    np.testing.assert_allclose(vg, 1 - vv, atol=1e-9)
    # the same panorama as three.js's: +X at the centre, +Z at u = 0.75
    np.testing.assert_array_equal(conv.latlong, CONVENTIONS["threejs"].latlong)
    np.testing.assert_allclose(gltf_ibl_sampler_dir_to_uv(np.array([1.0, 0, 0])), (0.5, 0.5))
    np.testing.assert_allclose(gltf_ibl_sampler_dir_to_uv(np.array([0, 0, 1.0])), (0.75, 0.5))
    up, right, back = np.array([0, 1.0, 0]), np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    np.testing.assert_allclose(np.cross(right, up), back)  # right-handed, as ours


# --------------------------------------------------------------------------
# Godot 4: servers/rendering/renderer_rd/shaders/environment/sky.glsl (and the GLES3
# sky.glsl), where SKY_COORDS, the panorama's texture coordinate, is made:
#   panorama_coords = vec2(atan(cube_normal.x, -cube_normal.z), acos(cube_normal.y));
#   if (panorama_coords.x < 0.0) panorama_coords.x += M_PI * 2.0;
#   panorama_coords /= vec2(M_PI * 2.0, M_PI);
# with cube_normal the world direction; Godot's textures have v = 0 on the first row.


def godot_panorama_coords(d):
    x = np.arctan2(d[..., 0], -d[..., 2])
    x = np.where(x < 0, x + 2 * PI, x)
    return x / (2 * PI), np.arccos(np.clip(d[..., 1], -1, 1)) / PI


def test_godot_latlong():
    conv = CONVENTIONS["godot"]
    np.testing.assert_array_equal(conv.axes, np.eye(3))
    ours, uu, vv = ours_grid(W, H)
    ug, vg = godot_panorama_coords(tool_dir(conv, ours))
    np.testing.assert_allclose(np.mod(ug - uu + 0.5, 1) - 0.5, 0, atol=1e-9)
    np.testing.assert_allclose(vg, vv, atol=1e-9)
    # -Z on the left edge, +X at a quarter, +Z at the centre: Mitsuba's layout
    np.testing.assert_allclose(godot_panorama_coords(np.array([0, 0, 1.0])), (0.5, 0.5))
    np.testing.assert_allclose(godot_panorama_coords(np.array([1.0, 0, 0])), (0.25, 0.5))
    np.testing.assert_array_equal(conv.latlong, CONVENTIONS["mitsuba"].latlong)


# --------------------------------------------------------------------------
# py360convert 1.0.4, the installed package itself.


def test_py360convert_latlong_helpers():
    utils = pytest.importorskip("py360convert.utils")
    conv = CONVENTIONS["py360convert"]
    ours, uu, vv = ours_grid(W, H)
    # reading (e2c, e2p): coor2uv puts pixel (x, y) at ((x+.5)/w - .5) 2pi, texel centres
    jj, ii = np.mgrid[0:H, 0:W].astype(np.float64)
    uv = utils.coor2uv(np.stack([ii, jj], -1), H, W)
    assert_dirs(file_dir(conv, utils.uv2unitxyz(uv)), ours)
    assert conv.pixel_rule == ("centre", "centre")
    # uv2coor is its inverse on our directions
    lon, lat = utils.xyz2uv(tool_dir(conv, ours))
    cx, cy = utils.uv2coor(lon[..., 0], lat[..., 0], H, W)
    np.testing.assert_allclose(np.mod(cx - ii + W / 2, W) - W / 2, 0, atol=1e-9)
    np.testing.assert_allclose(cy, jj, atol=1e-9)
    # writing (c2e): equirect_uvgrid is linspace(-pi, pi, w) x linspace(pi/2, -pi/2, h),
    # an edge-inclusive grid (documented in docs/conventions.md)
    lon_g, lat_g = utils.equirect_uvgrid(H, W)
    d = utils.uv2unitxyz(np.stack([lon_g, lat_g], -1).astype(np.float64))
    ue, ve = np.meshgrid(pixel_positions(W, "edge"), pixel_positions(H, "edge"))
    assert_dirs(file_dir(conv, d), ours_latlong(ue, ve), atol=1e-6)


def test_py360convert_e2c_end_to_end():
    py360 = pytest.importorskip("py360convert")
    conv = CONVENTIONS["py360convert"]
    w, h, n = 256, 128, 32
    ours, _, _ = ours_grid(w, h)
    faces = py360.e2c(ours.astype(np.float64), face_w=n, cube_format="list")
    xyz = py360.utils.xyzcube(n)  # (n, 6n, 3), faces F R B L U D: the directions e2c used
    got = unit(np.concatenate(faces, axis=1))  # our direction, interpolated by py360convert
    want = unit(file_dir(conv, xyz.astype(np.float64)))
    err = np.degrees(np.arccos(np.clip(np.sum(got * want, -1), -1, 1)))
    # half a lat-long texel is 0.7 deg here: the centre rule and the z flip are both exact
    assert np.percentile(err, 99) < 0.1 and np.median(err) < 0.05
    wrong = unit(xyz.astype(np.float64))  # identity instead of the z flip
    assert np.median(np.degrees(np.arccos(np.clip(np.sum(got * wrong, -1), -1, 1)))) > 30


# py360convert's cube faces (utils.xyzcube, the grid e2c writes), as docs/conventions.md
# tabulates them in our frame: face, our face, mirrored left-right, flipped top-bottom.
PY360_FACES = [
    ("F", 5, True, False),
    ("R", 0, True, False),
    ("B", 4, True, False),
    ("L", 1, True, False),
    ("U", 2, False, True),
    ("D", 3, False, True),
]


def test_py360convert_cube_faces():
    utils = pytest.importorskip("py360convert.utils")
    conv = CONVENTIONS["py360convert"]
    n = 6
    xyz = utils.xyzcube(n).astype(np.float64)
    p = pixel_positions(n, "edge")  # linspace(-0.5, 0.5, face_w): edge-inclusive
    ss, tt = np.meshgrid(p, p)
    for k, (_name, face, mirror, flip) in enumerate(PY360_FACES):
        s = 1 - ss if mirror else ss
        t = 1 - tt if flip else tt
        got = conv.to_ours(xyz[:, k * n : (k + 1) * n])
        assert_dirs(got, gl_face_dir(face, s, t), atol=1e-6)


# --------------------------------------------------------------------------
# skylibs 0.7.7 (envmap), the installed package itself.


def test_skylibs_latlong():
    envmap = pytest.importorskip("envmap")
    conv = CONVENTIONS["skylibs"]
    e = envmap.EnvironmentMap(H, "latlong")
    x, y, z, valid = e.worldCoordinates()
    assert valid.all()
    ours, _, _ = ours_grid(2 * H, H)
    assert_dirs(file_dir(conv, np.stack([x, y, z], -1)), ours, atol=1e-6)  # float32
    jj, ii = np.mgrid[0:H, 0 : 2 * H]
    x, y, z, _ = e.pixel2world(ii, jj)
    assert_dirs(file_dir(conv, np.stack([x, y, z], -1)), ours)
    pu, pv = e.world2pixel(*np.moveaxis(tool_dir(conv, ours), -1, 0))
    np.testing.assert_array_equal(np.mod(pu, 2 * H), ii)
    np.testing.assert_array_equal(pv, jj)


def test_skylibs_cube_is_mirrored_vcross():
    envmap = pytest.importorskip("envmap")
    conv = CONVENTIONS["skylibs"]
    n = 8
    x, y, z, valid = envmap.EnvironmentMap(4 * n, "cube").worldCoordinates()
    d_ours, ours_valid = ours_vcross(n)
    np.testing.assert_array_equal(valid, ours_valid)
    sky = np.stack([x, y, z], -1)[valid]
    assert conv.cube_layout == "vcross"
    assert_dirs(apply(conv.cube, d_ours[valid]), sky, atol=1e-6)
    # the lat-long matrix (identity) would not do: the cross is the mirrored world
    assert not np.allclose(unit(d_ours[valid]), unit(sky), atol=1e-3)


# --------------------------------------------------------------------------
# HDR Shop / ICT light probes.
# Lat-long: vgl.ict.usc.edu/Data/HighResProbes: u in [0, 2], v in [0, 1], theta = pi (u - 1),
# phi = pi v, D = (sin phi sin theta, cos phi, -sin phi cos theta); centre = -Z (forward).
# Vertical cross: Debevec, "Image-Based Lighting", HDR Imaging (Reinhard et al.) section
# 9.4.4, "Image to World", quoted by G. Ward on radiance-general (2010-06-13); u, v in [0, 1]
# over the whole 3x4 cross, v down; the cell tests are in cell units (3u, 4v).


def hdrshop_latlong(u2, v):
    theta, phi = PI * (u2 - 1), PI * v
    return np.stack([np.sin(phi) * np.sin(theta), np.cos(phi), -np.sin(phi) * np.cos(theta)], -1)


def debevec_cross_to_world(u, v):
    cu, cv = 3 * u, 4 * v
    out = np.full(u.shape + (3,), np.nan)
    one = np.ones_like(u)
    cells = [
        ((cu >= 1) & (cu <= 2) & (cv <= 1), ((u - 0.5) * 6, one, (v - 0.125) * -8)),  # up
        ((cu <= 1) & (cv >= 1) & (cv <= 2), (-one, (v - 0.375) * -8, (u - 1 / 6) * -6)),  # left
        ((cu >= 1) & (cu <= 2) & (cv >= 1) & (cv <= 2), ((u - 0.5) * 6, (v - 0.375) * -8, -one)),
        ((cu >= 2) & (cv >= 1) & (cv <= 2), (one, (v - 0.375) * -8, (u - 5 / 6) * 6)),  # right
        ((cu >= 1) & (cu <= 2) & (cv >= 2) & (cv <= 3), ((u - 0.5) * 6, -one, (v - 0.625) * 8)),
        ((cu >= 1) & (cu <= 2) & (cv >= 3), ((u - 0.5) * 6, (v - 0.875) * 8, one)),  # backward
    ]
    for mask, comps in cells:
        out[mask] = np.stack(comps, -1)[mask]
    return unit(out)


def test_hdrshop_latlong():
    conv = CONVENTIONS["hdrshop"]
    ours, uu, vv = ours_grid(W, H)
    assert_dirs(file_dir(conv, hdrshop_latlong(2 * uu, vv)), ours)
    np.testing.assert_allclose(hdrshop_latlong(1.0, 0.5), [0, 0, -1], atol=1e-12)


def test_hdrshop_vertical_cross():
    conv = CONVENTIONS["hdrshop"]
    n = 8
    d_ours, valid = ours_vcross(n)
    v, u = np.mgrid[0 : 4 * n, 0 : 3 * n]
    deb = debevec_cross_to_world((u + 0.5) / (3 * n), (v + 0.5) / (4 * n))
    assert conv.cube_layout == "vcross"
    assert_dirs(apply(conv.cube, d_ours[valid]), deb[valid])
    # the cross shows the real -Z (forward) in its centre cell, unmirrored: +X to the right
    c = deb[int(1.5 * n), int(1.5 * n)]  # just right of and below the centre of the cross
    np.testing.assert_allclose(c, unit([1 / 8, -1 / 8, -1]))


# --------------------------------------------------------------------------
# OpenEXR: src/lib/OpenEXR/ImfEnvmap.cpp (AcademySoftwareFoundation/openexr).


def exr_latlong_direction(x, y, w, h):
    # LatLongMap::latLong(dataWindow, pixelPosition) then LatLongMap::direction
    x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
    lat = -PI * (y / (h - 1) - 0.5)
    lon = -2 * PI * (x / (w - 1) - 0.5)
    return np.stack([np.sin(lon) * np.cos(lat), np.sin(lat), np.cos(lon) * np.cos(lat)], -1)


def exr_latlong_pixel(d, w, h):
    # LatLongMap::latLong(dir) and pixelPosition(dataWindow, latLong)
    r = np.hypot(d[..., 2], d[..., 0])
    lat = np.arcsin(d[..., 1] / np.linalg.norm(d, axis=-1))
    lat = np.where(r < np.abs(d[..., 1]), np.arccos(r) * np.sign(d[..., 1]), lat)
    lon = np.arctan2(d[..., 0], d[..., 2])
    return (lon / (-2 * PI) + 0.5) * (w - 1), (lat / -PI + 0.5) * (h - 1)


def test_openexr_latlong():
    conv = CONVENTIONS["openexr"]
    assert conv.pixel_rule == ("edge", "edge") and conv.cube_pixel_rule == "edge"
    jj, ii = np.mgrid[0:H, 0:W].astype(np.float64)
    u, v = conv.latlong_uv(W, H)
    uu, vv = np.meshgrid(u, v)
    np.testing.assert_allclose(uu, ii / (W - 1))  # x / (W - 1)
    assert_dirs(file_dir(conv, exr_latlong_direction(ii, jj, W, H)), ours_latlong(uu, vv))
    px, py = exr_latlong_pixel(tool_dir(conv, ours_latlong(uu, vv)[1:-1]), W, H)
    np.testing.assert_allclose(np.mod(px - ii[1:-1] + W / 2, W) - W / 2, 0, atol=1e-6)
    np.testing.assert_allclose(py, jj[1:-1], atol=1e-6)
    # "+Z at the centre, longitude decreasing to the right": lon = atan2(x, z)
    w = 101
    np.testing.assert_allclose(exr_latlong_direction(50.0, 25.0, w, 51), [0, 0, 1], atol=1e-12)
    d = exr_latlong_direction(np.arange(1.0, w - 1), 25.0, w, 51)
    lon = np.arctan2(d[:, 0], d[:, 2])
    assert np.all(np.diff(lon) < 0)
    np.testing.assert_allclose(exr_latlong_direction(25.0, 25.0, w, 51), [1, 0, 0], atol=1e-12)
    # OpenEXR's axes are ours, so its file shows its centre at our +Z and u = 0.75 at our
    # -X, where our own formula puts -Z and +X: the file's frame is half a turn about Y
    np.testing.assert_array_equal(conv.axes, np.eye(3))
    np.testing.assert_allclose(conv.latlong_frame @ [0, 0, -1.0], [0, 0, 1])
    np.testing.assert_allclose(conv.latlong_frame @ [1, 0, 0.0], [-1, 0, 0])


def exr_cube_direction(face, pif_x, pif_y, sof):
    # CubeMap::direction: pos = pif / (sof - 1) * 2 - 1, then per face
    px, py = pif_x / (sof - 1) * 2 - 1, pif_y / (sof - 1) * 2 - 1
    one = np.ones_like(px)
    return np.stack(
        {
            0: (one, px, py),
            1: (-one, px, py),
            2: (px, one, py),
            3: (px, -one, py),
            4: (px, py, one),
            5: (px, py, -one),
        }[face],
        -1,
    )


def exr_cube_pixel(face, pif_x, pif_y, sof):
    # CubeMap::pixelPosition: where positionInFace lands in the image (dwf.min.y = face*sof)
    lo_x, hi_x, lo_y, hi_y = 0, sof - 1, face * sof, face * sof + sof - 1
    return {
        0: (lo_x + pif_y, hi_y - pif_x),
        1: (hi_x - pif_y, hi_y - pif_x),
        2: (lo_x + pif_x, hi_y - pif_y),
        3: (lo_x + pif_x, lo_y + pif_y),
        4: (hi_x - pif_x, hi_y - pif_y),
        5: (lo_x + pif_x, hi_y - pif_y),
    }[face]


def exr_face_and_pif(d, sof):
    # CubeMap::faceAndPixelPosition
    ax, ay, az = np.abs(d)
    if ax >= ay and ax >= az:
        return (
            (0 if d[0] > 0 else 1),
            (d[1] / ax + 1) / 2 * (sof - 1),
            (d[2] / ax + 1) / 2 * (sof - 1),
        )
    if ay >= az:
        return (
            (2 if d[1] > 0 else 3),
            (d[0] / ay + 1) / 2 * (sof - 1),
            (d[2] / ay + 1) / 2 * (sof - 1),
        )
    return (4 if d[2] > 0 else 5), (d[0] / az + 1) / 2 * (sof - 1), (d[1] / az + 1) / 2 * (sof - 1)


@pytest.mark.parametrize("n", [2, 5, 8])
def test_openexr_cube_faces_match_imfenvmap(n):
    dirs = openexr_cube_directions(n)
    assert dirs.shape == (6, n, n, 3)
    image = np.full((6 * n, n, 3), np.nan)
    pif_y, pif_x = np.mgrid[0:n, 0:n].astype(np.float64)
    for face in range(6):
        px, py = exr_cube_pixel(face, pif_x, pif_y, n)
        image[py.astype(int), px.astype(int)] = unit(exr_cube_direction(face, pif_x, pif_y, n))
    assert not np.isnan(image).any()  # pixelPosition covers every texel once
    assert_dirs(dirs.reshape(6 * n, n, 3), image)
    # faceAndPixelPosition sends each texel direction back to the same face texel
    for face in range(6):
        for r in range(n):
            for c in range(n):
                f, pxf, pyf = exr_face_and_pif(dirs[face, r, c], n)
                if f == face:  # edges and corners belong to several faces
                    ix, iy = exr_cube_pixel(face, pxf, pyf, n)
                    assert (round(ix), round(iy)) == (c, face * n + r)


def test_openexr_cube_face_table_statements():
    # "each with its own orientation", in OpenEXR's frame, as docs/conventions.md states
    f = OPENEXR_CUBE_FACES
    np.testing.assert_allclose(f["+X"] @ [1, 0, 1], [1, 0, 1])  # right edge of +X is +Z
    np.testing.assert_allclose(f["+Z"] @ [1, 0, 1], [-1, 0, 1])  # right edge of +Z is -X
    np.testing.assert_allclose(f["+Y"] @ [0, -1, 1], [0, 1, 1])  # top edge of +Y is +Z
    np.testing.assert_allclose(f["-Y"] @ [0, 1, 1], [0, -1, 1])  # bottom edge of -Y is +Z
    for m in f.values():  # every face is seen unmirrored from inside (right-handed)
        right, down, centre = m[:, 0], m[:, 1], m[:, 2]
        np.testing.assert_allclose(np.cross(right, -down), -centre)


def test_openexr_faces_are_ours_mirrored():
    # docs/conventions.md: OpenEXR face +X is our -X face, -X our +X, +-Y our +-Y, +Z our -Z,
    # -Z our +Z (matrix = diag(-1, 1, -1)), each mirrored left-right, positions x/(N-1)
    conv = CONVENTIONS["openexr"]
    n = 7
    ours_face = [1, 0, 2, 3, 5, 4]
    p = pixel_positions(n, "edge")
    ss, tt = np.meshgrid(p, p)
    dirs = openexr_cube_directions(n)
    for k in range(6):
        assert_dirs(apply(conv.cube.T, dirs[k]), gl_face_dir(ours_face[k], 1 - ss, tt))


# real data: the ILM pair is one scene as lat-long and as cube, both `envmap` files


def _read_exr(path):
    oiio = pytest.importorskip("OpenImageIO")
    buf = oiio.ImageBuf(str(path))
    if buf.has_error:
        pytest.skip(f"cannot read {path}")
    return np.asarray(buf.get_pixels(oiio.FLOAT))[..., :3].astype(np.float64)


def _bilinear_wrap(img, x, y):
    h, w = img.shape[:2]
    x0, y0 = np.floor(x).astype(int), np.clip(np.floor(y).astype(int), 0, h - 2)
    fx, fy = (x - x0)[..., None], np.clip(y - y0, 0, 1)[..., None]
    x0, x1 = np.mod(x0, w), np.mod(x0 + 1, w)
    top = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
    bot = img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x1] * fx
    return top * (1 - fy) + bot * fy


def _log_lum(rgb):
    return np.log(np.maximum(rgb @ [0.2126, 0.7152, 0.0722], 1e-4))


@pytest.mark.parametrize(
    "latlong, cube, min_corr",
    [
        ("latlong/KernerEnvLatLong.exr", "cube/KernerEnvCube.exr", 0.99),
        # thin lines and text: bilinear resampling blurs them, so a lower bar
        ("testpattern/OrientationLatLong.exr", "testpattern/OrientationCube.exr", 0.85),
    ],
)
def test_openexr_real_pair(latlong, cube, min_corr):
    if not (DATA / latlong).exists() or not (DATA / cube).exists():
        pytest.skip("shared data absent")
    conv = CONVENTIONS["openexr"]
    ll, cb = _read_exr(DATA / latlong), _read_exr(DATA / cube)
    n = cb.shape[1]
    h, w = ll.shape[:2]
    truth = _log_lum(cb.reshape(6, n, n, 3))

    def compare(dirs_exr, edge=True):
        # our lat-long formula inverted, at OpenEXR's pixel rule (x = u (W-1)) or ours
        d = unit(file_dir(conv, dirs_exr))
        u = np.arctan2(d[..., 0], -d[..., 2]) / (2 * PI) + 0.5
        v = np.arccos(np.clip(d[..., 1], -1, 1)) / PI
        x, y = (u * (w - 1), v * (h - 1)) if edge else (u * w - 0.5, v * h - 0.5)
        got = _log_lum(_bilinear_wrap(ll, x, y))
        return np.corrcoef(truth.ravel(), got.ravel())[0, 1], np.mean(np.abs(truth - got))

    dirs = openexr_cube_directions(n)
    good, err = compare(dirs)
    assert good > min_corr, good
    # controls: faces mirrored left-right, or the file taken as already in our frame
    mirrored, _ = compare(dirs[:, :, ::-1])
    no_matrix, _ = compare(tool_dir(conv, dirs))  # file_dir then undoes it: identity
    assert good > mirrored + 0.3 and good > no_matrix + 0.3, (good, mirrored, no_matrix)
    # the edge-inclusive rule fits better than texel centres, on both images
    p = 2 * pixel_positions(n, "centre") - 1
    b, a = np.meshgrid(p, p, indexing="ij")
    abc = np.stack([a, b, np.ones_like(a)], axis=-1)
    centred = np.stack([abc @ f.T for f in OPENEXR_CUBE_FACES.values()])
    _, err_centre = compare(centred, edge=False)
    assert err < 0.85 * err_centre, (err, err_centre)


# --------------------------------------------------------------------------
# Blinn & Newell 1976 (CACM 19(10)), as stated in the brief: polar axis z,
# rho = arccos(-r_z), phi = atan2(r_y, r_x); pixel mapping taken as u = phi/2pi + 1/2
# (phi in (-pi, pi] across the width), v = rho/pi (rho = 0, i.e. -z, on the top row).


def blinn_newell_uv(r):
    rho = np.arccos(np.clip(-r[..., 2], -1, 1))
    phi = np.arctan2(r[..., 1], r[..., 0])
    return phi / (2 * PI) + 0.5, rho / PI


def test_blinn_newell():
    conv = CONVENTIONS["blinn-newell"]
    ours, uu, vv = ours_grid(W, H)
    u, v = blinn_newell_uv(tool_dir(conv, ours))
    np.testing.assert_allclose(np.mod(u - uu + 0.5, 1) - 0.5, 0, atol=1e-9)
    np.testing.assert_allclose(v, vv, atol=1e-9)
    # the top row is -z, and in ours -z is +Y: the pole axis z is our vertical
    np.testing.assert_allclose(conv.to_ours([0, 0, -1.0]), [0, 1, 0])
    assert conv.det == pytest.approx(1)


@pytest.mark.parametrize(
    "variant, extra, det",
    [
        ("phi from 0 at the left edge", np.diag([-1.0, -1, 1]), 1),
        ("rho = 0 on the bottom row", np.diag([1.0, 1, -1]), -1),
    ],
)
def test_blinn_newell_other_readings(variant, extra, det):
    # docs/conventions.md: the alternative pixel mappings are M @ extra
    m = CONVENTIONS["blinn-newell"].latlong.T @ extra
    ours, uu, vv = ours_grid(W, H)
    r = apply(m.T, ours)
    rho = np.arccos(np.clip(-r[..., 2], -1, 1))
    phi = np.arctan2(r[..., 1], r[..., 0])
    if variant.startswith("phi"):
        u, v = np.mod(phi, 2 * PI) / (2 * PI), rho / PI
    else:
        u, v = phi / (2 * PI) + 0.5, 1 - rho / PI
    np.testing.assert_allclose(np.mod(u - uu + 0.5, 1) - 0.5, 0, atol=1e-9)
    np.testing.assert_allclose(v, vv, atol=1e-9)
    assert round(np.linalg.det(m)) == det


# --------------------------------------------------------------------------
# rotation_matrix / parse_rotation


def _ry(a):
    c, s = math.cos(math.radians(a)), math.sin(math.radians(a))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rx(a):
    c, s = math.cos(math.radians(a)), math.sin(math.radians(a))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rz(a):
    c, s = math.cos(math.radians(a)), math.sin(math.radians(a))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


@pytest.mark.parametrize("angles", [(0, 0, 0), (90, 0, 0), (30, -40, 75), (-170, 89, 12.5)])
def test_rotation_matrix_orthogonal_and_order(angles):
    r = rotation_matrix(*angles)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1)
    yaw, pitch, roll = angles
    np.testing.assert_allclose(r, _ry(yaw) @ _rx(pitch) @ _rz(roll), atol=1e-12)


def test_rotation_matrix_directions():
    np.testing.assert_allclose(rotation_matrix(yaw=90) @ [0, 0, -1], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rotation_matrix(pitch=90) @ [0, 0, -1], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(rotation_matrix(roll=90) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    # roll is applied first, yaw last
    r = rotation_matrix(yaw=90, roll=90)
    np.testing.assert_allclose(r @ [1, 0, 0], rotation_matrix(yaw=90) @ [0, 1, 0], atol=1e-12)


def test_parse_rotation():
    np.testing.assert_allclose(parse_rotation("30"), rotation_matrix(30))
    np.testing.assert_allclose(parse_rotation(" 30 , -40 "), rotation_matrix(30, -40))
    np.testing.assert_allclose(parse_rotation("30,-40,75"), rotation_matrix(30, -40, 75))
    np.testing.assert_allclose(parse_rotation("1e1,0,0"), rotation_matrix(10))


@pytest.mark.parametrize("text", ["", "abc", "1,,2", "1,2,3,4", "nan", "inf,0", "90;0"])
def test_parse_rotation_rejects(text):
    with pytest.raises(LightprobeError, match="yaw,pitch,roll"):
        parse_rotation(text)


def test_unit_directions_normalises_and_names_the_problem():
    d = unit_directions([[0.0, 3.0, 4.0], [2.0, 0.0, 0.0]])
    np.testing.assert_allclose(d, [[0.0, 0.6, 0.8], [1.0, 0.0, 0.0]], rtol=0, atol=1e-15)
    assert unit_directions(np.ones((2, 2, 3))).shape == (2, 2, 3)
    cases = [
        (np.ones((2, 2, 3)), dict(rows=True), r"shape \(N, 3\), got shape \(2, 2, 3\)"),
        (np.ones(4), {}, r"shape \(\.\.\., 3\), got shape \(4,\)"),
        ([[np.nan, 0, 1], [np.inf, 0, 0]], {}, "2 non-finite values"),
        ([[0, 0, 0], [0, 1, 0], [0, 0, 0]], {}, "2 zero vectors"),
    ]
    for d, kw, msg in cases:
        with pytest.raises(LightprobeError, match=msg):
            unit_directions(d, **kw)


def test_elevation_azimuth_inverts_the_sun_direction():
    from lightprobe.sky import sun_direction

    for el, az in [(30.0, 135.0), (-10.0, 350.0), (89.0, 0.5), (0.0, 270.0), (-89.0, 90.0)]:
        got = elevation_azimuth(sun_direction(el, az))
        np.testing.assert_allclose(got, (el, az), atol=1e-9)
    assert elevation_azimuth([0.0, 0.0, -1.0]) == (0.0, 0.0)  # -Z is north
    assert elevation_azimuth([1.0, 0.0, 0.0]) == (0.0, 90.0)  # +X is east
