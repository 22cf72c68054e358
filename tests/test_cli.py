"""The ``lightprobe`` command line: every command's happy path, and every bad input.

Most calls go through :func:`lightprobe.cli.main` in-process (fast); a few run
the installed ``lightprobe`` executable to check exit codes and that nothing
prints a traceback.

The input map used throughout is linear in the direction,
``L(d) = (1.2 + x, 1.2 + y, 1.2 + z)``, so the colour read back at any
direction says which direction it came from: orientation, rotation, basis
and convention errors show up as wrong colours, and resampling a linear
function is accurate to a few thousandths.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest
from PIL import Image as PILImage

import lightprobe as lp
from lightprobe.cli import main, parse_basis
from lightprobe.frames import CONVENTIONS, rotation_matrix
from lightprobe.io import read_image

SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
PROJ_NAMES = ("latlong", "cube", "sphere", "angular", "octahedral", "paraboloid")
AXES = {
    "+X": (1, 0, 0),
    "-X": (-1, 0, 0),
    "+Y": (0, 1, 0),
    "-Y": (0, -1, 0),
    "+Z": (0, 0, 1),
    "-Z": (0, 0, -1),
}


def linear_radiance(d: np.ndarray) -> np.ndarray:
    d = np.asarray(d, np.float64)
    return 1.2 + d


def unit(d) -> np.ndarray:
    d = np.asarray(d, np.float64)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def random_dirs(n: int = 400, seed: int = 0) -> np.ndarray:
    return unit(np.random.default_rng(seed).normal(size=(n, 3)))


def our_latlong_dir(u, v) -> np.ndarray:
    """The README's lat-long formula, written out here independently of the package."""
    phi, theta = 2 * np.pi * (np.asarray(u) - 0.5), np.pi * np.asarray(v)
    return np.stack(
        np.broadcast_arrays(
            np.sin(theta) * np.sin(phi), np.cos(theta), -np.sin(theta) * np.cos(phi)
        ),
        axis=-1,
    )


def read_raw(path) -> np.ndarray:
    """Pixels of a file as stored, through OpenImageIO (not the package's reader)."""
    buf = oiio.ImageBuf(str(path))
    assert not buf.has_error, buf.geterror()
    return np.asarray(buf.get_pixels(oiio.FLOAT), np.float64)


def write_raw(path, pixels) -> None:
    """Write float pixels with OpenImageIO, bypassing the package's checks."""
    a = np.ascontiguousarray(pixels, np.float32)
    h, w, c = a.shape
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), oiio.ImageSpec(w, h, c, oiio.FLOAT))
    assert out.write_image(a)
    out.close()


def listing(directory) -> dict[str, int]:
    """Every file under ``directory`` with its size, to check a failed run left nothing."""
    return {
        str(p.relative_to(directory)): p.stat().st_size
        for p in sorted(Path(directory).rglob("*"))
        if p.is_file()
    }


def one_line(text: str) -> str:
    """Whitespace-normalised text (a message may hold line breaks of its own)."""
    return " ".join(text.split())


@pytest.fixture
def cli(capsys):
    """``cli(*args) -> (exit code, stdout, stderr)`` through lightprobe.cli.main in-process."""

    def run(*args):
        capsys.readouterr()
        rc = main([str(a) for a in args])
        out, err = capsys.readouterr()
        return rc, out, err

    return run


@pytest.fixture
def work(tmp_path, monkeypatch):
    """A working directory holding ``in.exr`` (a 64x32 lat-long of linear_radiance)."""
    monkeypatch.chdir(tmp_path)
    env = lp.EnvMap.from_function(linear_radiance, "latlong", 64, supersample=2)
    lp.save(env, tmp_path / "in.exr", dtype="float")
    return tmp_path


def check_linear(env: lp.EnvMap, dirs=None, atol=0.03, rotation=None):
    """The map holds linear_radiance (turned by ``rotation``) at ``dirs``."""
    dirs = random_dirs() if dirs is None else np.asarray(dirs, np.float64)
    want = linear_radiance(dirs if rotation is None else dirs @ rotation)  # L(R^T d)
    got = env.sample(dirs)[..., :3]
    np.testing.assert_allclose(got, want, atol=atol)


# ----------------------------------------------------------------------- convert


@pytest.mark.parametrize("proj", PROJ_NAMES)
def test_convert_to_each_projection_reloads_with_the_right_shape(cli, work, proj):
    rc, _, err = cli("convert", "in.exr", "out.exr", "--to", proj, "--size", 32, "--dtype", "float")
    assert rc == 0, err
    assert "wrote" in err
    env = lp.load("out.exr", proj)
    expected = {
        "latlong": (1, 16, 32),
        "cube": (6, 32, 32),
        "paraboloid": (1, 32, 64),
    }.get(proj, (1, 32, 32))
    assert env.shape == expected and env.channels == 3
    assert env.projection.name == proj
    valid = env.solid_angles() > 0
    assert np.all(np.isfinite(env.faces)) and np.all(env.faces[~valid] == 0)
    dirs = random_dirs()
    if proj == "sphere":  # the rim of a mirror ball is one direction (f = -Z): stay off it
        dirs = dirs[dirs[:, 2] > -np.cos(np.radians(45))]
    check_linear(env, dirs, atol=0.05)
    assert env.integral() == pytest.approx(4 * np.pi * 1.2 * np.ones(3), rel=2e-3)


def test_convert_default_size_keeps_the_resolution(cli, work):
    rc, _, err = cli("convert", "in.exr", "cube.exr", "--to", "cube")
    assert rc == 0, err
    n = lp.load("cube.exr").size
    assert n & (n - 1) == 0  # a power of two, as GPUs want
    assert 0.5 <= 6 * n * n / (64 * 32) <= 2  # the nearest one to as many texels


@pytest.mark.parametrize("text, width", [("2k", 2048), ("2K", 2048), ("1k", 1024), ("96", 96)])
def test_size_suffix_k_is_1024(cli, work, text, width):
    rc, _, err = cli("convert", "in.exr", "big.exr", "--to", "latlong", "--size", text)
    assert rc == 0, err
    assert read_raw("big.exr").shape == (width // 2, width, 3)


LAYOUT_SHAPES = {
    "hcross": (3, 4),
    "vcross": (4, 3),
    "hstrip": (1, 6),
    "vstrip": (6, 1),
}


@pytest.mark.parametrize("layout", [*LAYOUT_SHAPES, "faces"])
def test_every_cube_layout_and_back(cli, work, layout):
    n = 16
    rc, _, err = cli(
        "convert", "in.exr", "ref.exr", "--to", "cube", "--size", n, "--dtype", "float"
    )
    assert rc == 0, err
    ref = lp.load("ref.exr")
    rc, _, err = cli(
        "convert",
        "in.exr",
        "c.exr",
        "--to",
        "cube",
        "--size",
        n,
        "--layout",
        layout,
        "--dtype",
        "float",
    )
    assert rc == 0, err
    if layout == "faces":
        names = [f"c_{s}.exr" for s in ("px", "nx", "py", "ny", "pz", "nz")]
        assert not Path("c.exr").exists()
        for k, name in enumerate(names):
            face = read_raw(name)
            assert face.shape == (n, n, 3)
            np.testing.assert_array_equal(face, ref.faces[k])  # face order +X -X +Y -Y +Z -Z
    else:
        rows, cols = LAYOUT_SHAPES[layout]
        assert read_raw("c.exr").shape == (rows * n, cols * n, 3)
    # read back, with the layout given and guessed
    for extra in (("--in-layout", layout), ()):
        rc, _, err = cli("convert", "c.exr", "back.exr", "--to", "cube", *extra, "--dtype", "float")
        assert rc == 0, (extra, err)
        back = lp.load("back.exr")
        np.testing.assert_array_equal(back.faces, ref.faces)
        rc, _, err = cli("convert", "c.exr", "ll.exr", "--to", "latlong", "--size", 64, *extra)
        assert rc == 0, (extra, err)
        check_linear(lp.load("ll.exr"), atol=0.04)


def test_openexr_layout_with_the_openexr_convention(cli, work):
    rc, _, err = cli(
        "convert",
        "in.exr",
        "exr.exr",
        "--to",
        "cube",
        "--size",
        16,
        "--out-convention",
        "openexr",
        "--layout",
        "openexr",
        "--dtype",
        "float",
    )
    assert rc == 0, err
    assert read_raw("exr.exr").shape == (6 * 16, 16, 3)
    env = lp.load("exr.exr")  # the envmap attribute selects the openexr convention
    check_linear(env, atol=0.05)


@pytest.mark.parametrize(
    "rotate, moved",
    [
        ("90,0,0", {"-X": "-Z", "+Z": "-X", "+Y": "+Y"}),  # yaw 90: -Z content goes to -X
        ("0,90,0", {"+Y": "-Z", "-Z": "-Y", "+X": "+X"}),
        ("0,0,90", {"+Y": "+X", "-X": "+Y", "+Z": "+Z"}),
        ("90", {"-X": "-Z"}),
    ],
)
def test_rotate_moves_content(cli, work, rotate, moved):
    rc, _, err = cli(
        "convert",
        "in.exr",
        "rot.exr",
        "--to",
        "latlong",
        "--size",
        64,
        "--rotate",
        rotate,
        "--dtype",
        "float",
    )
    assert rc == 0, err
    env = lp.load("rot.exr")
    for where, came_from in moved.items():
        np.testing.assert_allclose(
            env.sample(np.array(AXES[where], float))[:3],
            linear_radiance(AXES[came_from]),
            atol=0.03,
            err_msg=f"--rotate {rotate}: {where} should show what was at {came_from}",
        )
    yaw, pitch, roll = (list(map(float, rotate.split(","))) + [0, 0])[:3]
    check_linear(env, rotation=rotation_matrix(yaw, pitch, roll), atol=0.04)


def test_rotate_cube_output(cli, work):
    rc, _, err = cli("convert", "in.exr", "rc.exr", "--to", "cube", "--size", 16, "--rotate", "90")
    assert rc == 0, err
    check_linear(lp.load("rc.exr"), rotation=rotation_matrix(90), atol=0.05)


@pytest.mark.parametrize(
    "preset, kind",
    [
        pytest.param(n, k) if (n, k) == ("unreal", "latlong") else (n, k)
        for n in sorted(CONVENTIONS)
        for k in ("latlong", "cube")
    ],
)
def test_out_convention_then_in_convention_round_trips(cli, work, preset, kind):
    rc, _, err = cli(
        "convert",
        "in.exr",
        "conv.exr",
        "--to",
        kind,
        "--size",
        64 if kind == "latlong" else 16,
        "--out-convention",
        preset,
        "--dtype",
        "float",
    )
    assert rc == 0, err
    rc, _, err = cli(
        "convert",
        "conv.exr",
        "back.exr",
        "--to",
        "latlong",
        "--size",
        64,
        "--in-convention",
        preset,
        "--dtype",
        "float",
    )
    assert rc == 0, err
    check_linear(lp.load("back.exr"), atol=0.06)


@pytest.mark.parametrize("preset", sorted(CONVENTIONS))
def test_out_convention_latlong_pixels_follow_the_preset_definition(cli, work, preset):
    """frames.py: pixel (u, v) of a tool's lat-long (u, v at the tool's pixel rule) holds
    the radiance the tool shows there, our direction ``latlong_frame @ our_dir(u, v)``.
    """
    rc, _, err = cli(
        "convert",
        "in.exr",
        "tool.exr",
        "--to",
        "latlong",
        "--size",
        64,
        "--out-convention",
        preset,
        "--dtype",
        "float",
    )
    assert rc == 0, err
    raw = read_raw("tool.exr")
    h, w = raw.shape[:2]
    u, v = CONVENTIONS[preset].latlong_uv(w, h)
    d = our_latlong_dir(u[None, :], v[:, None]) @ CONVENTIONS[preset].latlong_frame.T
    np.testing.assert_allclose(raw, linear_radiance(d), atol=0.06)


def test_out_convention_openexr_latlong_has_plus_z_of_openexr_at_the_centre(cli, work):
    """ImfEnvmap.cpp: the centre column of an OpenEXR lat-long is OpenEXR's +Z, and
    OpenEXR's axes are ours."""
    rc, _, err = cli(
        "convert",
        "in.exr",
        "exr.exr",
        "--to",
        "latlong",
        "--size",
        64,
        "--out-convention",
        "openexr",
        "--dtype",
        "float",
    )
    assert rc == 0, err
    assert read_image("exr.exr").attributes["envmap"] == "latlong"
    raw = read_raw("exr.exr")
    centre = raw[15:17, 31:33].mean(axis=(0, 1))  # x/(W-1) = 0.5 between columns 31 and 32
    edge = raw[15:17, [0, -1]].mean(axis=(0, 1))
    want_centre, want_edge = linear_radiance([0, 0, 1]), linear_radiance([0, 0, -1])
    np.testing.assert_allclose(centre, want_centre, atol=0.05)
    np.testing.assert_allclose(edge, want_edge, atol=0.05)


@pytest.mark.parametrize(
    "proj, basis, centre, right, top",
    [
        # sphere: the centre shows -f, h = f x u to the right, u up
        ("sphere", None, "+Z", "+X", "+Y"),
        ("sphere", "+x,+z", "-X", "-Y", "+Z"),
        ("sphere", "1,0,0,0,0,1", "-X", "-Y", "+Z"),
        ("sphere", "-y,-z", "+Y", "+X", "-Z"),
        # angular: the centre is f
        ("angular", None, "-Z", "+X", "+Y"),
        ("angular", "+x,+z", "+X", "-Y", "+Z"),
    ],
)
def test_basis_places_directions(cli, work, proj, basis, centre, right, top):
    n = 64
    extra = ("--basis", basis) if basis else ()
    rc, _, err = cli(
        "convert", "in.exr", "disc.exr", "--to", proj, "--size", n, *extra, "--dtype", "float"
    )
    assert rc == 0, err
    raw = read_raw("disc.exr")
    assert raw.shape == (n, n, 3)
    assert np.all(raw[0, 0] == 0) and np.all(raw[-1, -1] == 0)  # outside the disc
    c = n // 2
    # the texels next to the centre, and half-way to the rim on the right and at the top
    # (for the sphere map, r = 0.7 of the disc is ~88 degrees from -f: close to h and u)
    probes = {
        "centre": raw[c - 1 : c + 1, c - 1 : c + 1].mean(axis=(0, 1)),
        "right": raw[c - 1 : c + 1, c + 22].mean(axis=0),
        "top": raw[c - 23, c - 1 : c + 1].mean(axis=0),
    }
    if proj == "angular":  # r = 0.5 is 90 degrees from f
        probes["right"] = raw[c - 1 : c + 1, c + 15 : c + 17].mean(axis=(0, 1))
        probes["top"] = raw[c - 17 : c - 15, c - 1 : c + 1].mean(axis=(0, 1))
    for where, axis in (("centre", centre), ("right", right), ("top", top)):
        np.testing.assert_allclose(
            probes[where], linear_radiance(AXES[axis]), atol=0.15, err_msg=f"{where} != {axis}"
        )
    # and back, with the same basis as --in-basis
    extra_in = ("--in-basis", basis) if basis else ()
    rc, _, err = cli(
        "convert",
        "disc.exr",
        "back.exr",
        "--from",
        proj,
        "--to",
        "latlong",
        "--size",
        64,
        *extra_in,
    )
    assert rc == 0, err
    back = lp.load("back.exr")
    dirs = random_dirs()
    if proj == "sphere":  # the rim (f) of a mirror ball is degenerate: stay 45 deg off it
        f = lp.get_projection(proj, **parse_basis(basis))._hub[2]
        dirs = dirs[dirs @ f < np.cos(np.radians(45))]
    check_linear(back, dirs, atol=0.08)


# ------------------------------------------------------------------- other commands


def test_info_json(cli, work):
    rc, out, err = cli("info", "in.exr", "--json")
    assert rc == 0, err
    report = json.loads(out)
    assert report["projection"] == "latlong" and report["size"] == "64x32"
    assert report["channels"] == 3
    assert report["integral"] == pytest.approx([4 * np.pi * 1.2] * 3, rel=1e-3)
    assert report["nan_texels"] == report["inf_texels"] == report["negative_texels"] == 0
    # brightest texel: luminance 0.2126 x + 0.7152 y + 0.0722 z is largest near that direction
    best = unit([0.2126, 0.7152, 0.0722])
    assert np.dot(report["brightest_direction"], best) > np.cos(np.radians(8))
    rc, out, err = cli("info", "in.exr")
    assert rc == 0, err
    assert "luminance_max" in out and "projection" in out


def test_info_counts_bad_texels_without_failing(cli, work):
    px = np.ones((16, 32, 3), np.float32)
    px[0, 0, 0], px[1, 1, 1], px[2, 2, 2], px[3, 3] = np.nan, np.inf, -1.0, -2.0
    write_raw("bad.exr", px)
    rc, out, err = cli("info", "bad.exr", "--json")
    assert rc == 0, err
    report = json.loads(out)
    assert (report["nan_texels"], report["inf_texels"], report["negative_texels"]) == (1, 1, 2)


def test_sky_means_one_sky_everywhere(cli, work):
    """``lightprobe sky`` with no options, ``sky`` as render's and bake's ENV and
    ``lp.sky`` share their sun and turbidity."""
    from lightprobe import cli_render

    rc, _, err = cli("sky", "sky.exr", "--size", 1024)
    assert rc == 0, err
    written = read_raw("sky.exr")
    np.testing.assert_array_equal(written, lp.sky(1024).pixels)
    np.testing.assert_array_equal(cli_render._environment("sky", None).pixels, written)


@pytest.mark.parametrize("to, shape", [("latlong", (32, 64, 3)), ("cube", (48, 64, 3))])
def test_sky(cli, work, to, shape):
    size = 64 if to == "latlong" else 16
    rc, _, err = cli(
        "sky",
        "sky.exr",
        "--size",
        size,
        "--to",
        to,
        "--sun-elevation",
        40,
        "--sun-azimuth",
        90,
        "--turbidity",
        2.5,
    )
    assert rc == 0, err
    assert read_raw("sky.exr").shape == shape
    rc, out, err = cli("info", "sky.exr", "--json")
    assert rc == 0, err
    report = json.loads(out)
    assert report["brightest_elevation_deg"] == pytest.approx(40, abs=4)
    assert report["brightest_azimuth_deg"] == pytest.approx(90, abs=4)
    assert (
        report["luminance_max"] > 100 * report["luminance_mean_texel"]
    )  # a sun, even when smeared


def test_pattern_faces_carry_their_tints(cli, work):
    rc, _, err = cli("pattern", "pat.exr", "--size", 128, "--to", "cube", "--dtype", "float")
    assert rc == 0, err
    assert read_raw("pat.exr").shape == (384, 512, 3)
    env = lp.load("pat.exr")
    tint = np.median(env.faces, axis=(1, 2))  # (6, 3): mostly the face's own tint
    primaries = {0: 0, 2: 1, 4: 2}  # +X red, +Y green, +Z blue; the negatives their complements
    for face, ch in primaries.items():
        others = [c for c in range(3) if c != ch]
        assert tint[face, ch] > tint[face, others].max() + 0.1, (face, tint[face])
        assert tint[face + 1, ch] < tint[face + 1, others].min() - 0.1, (face + 1, tint[face + 1])
    # a lat-long of the pattern: +X (u = 0.75) is red there too
    rc, _, err = cli("pattern", "pat_ll.exr", "--size", 128, "--dtype", "float")
    assert rc == 0, err
    ll = lp.load("pat_ll.exr")
    assert ll.shape == (1, 64, 128)
    near_x = ll.sample(unit([[1, 0.3, 0.3], [1, -0.3, -0.3], [1, 0.3, -0.3]]))
    assert np.all(near_x[:, 0] > near_x[:, 1:].max(axis=1))


def test_pattern_png_faces(cli, work):
    rc, _, err = cli("pattern", "p.png", "--size", 16, "--to", "cube", "--layout", "faces")
    assert rc == 0, err
    for s in ("px", "nx", "py", "ny", "pz", "nz"):
        with PILImage.open(f"p_{s}.png") as im:
            assert im.size == (16, 16) and im.mode == "RGB"


def test_png_output_uses_exposure_and_tonemap(cli, work):
    for name, extra in (
        ("a.png", ()),
        ("b.png", ("--exposure", -3)),
        ("c.png", ("--tonemap", "clamp")),
    ):
        rc, _, err = cli("convert", "in.exr", name, "--to", "latlong", "--size", 32, *extra)
        assert rc == 0, err
    a, b, c = (np.asarray(PILImage.open(n), float) for n in ("a.png", "b.png", "c.png"))
    assert a.shape == (16, 32, 3)
    assert b.mean() < a.mean() - 20  # three stops darker
    assert c.max() == 255  # clamp saturates values above 1


def test_demo_writes_contact_sheet_and_every_projection(tmp_path):
    out = tmp_path / "demo"
    proc = subprocess.run(
        [sys.executable, "-m", "lightprobe.cli", "demo", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,  # a hang guard: cold kernel caches at a load of 8 took over 120 s
    )
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    with PILImage.open(out / "contact_sheet.png") as sheet:
        assert sheet.format == "PNG" and sheet.width > 600 and sheet.height > 300
        assert np.asarray(sheet.convert("L")).std() > 10  # not blank
    for source in ("sky", "pattern"):
        for proj in PROJ_NAMES:
            env = lp.load(out / f"{source}_{proj}.exr", proj)
            assert env.projection.name == proj
            assert np.isfinite(env.faces).all() and env.faces.max() > 0
    for layout in LAYOUT_SHAPES:
        assert (out / f"pattern_{layout}.png").is_file()
    for s in ("px", "nx", "py", "ny", "pz", "nz"):
        assert (out / f"pattern_faces_{s}.png").is_file()
    assert not [p for p in os.listdir(out) if p.startswith(".")]  # no temporary files


# ---------------------------------------------------------------------- bad inputs


@pytest.fixture
def bad_files(work):
    """Inputs that must be refused, next to in.exr."""
    rng = np.random.default_rng(7)
    Path("in.foo").write_bytes(b"not an image")
    Path("random.exr").write_bytes(rng.bytes(4096))
    Path("random.hdr").write_bytes(rng.bytes(4096))
    write_raw("r300x200.exr", np.ones((200, 300, 3)))
    write_raw("square.exr", np.ones((64, 64, 3)))
    write_raw("cross102x75.exr", np.ones((75, 102, 3)))  # ~4:3, width not divisible by 4
    bad = np.ones((16, 32, 3), np.float32)
    bad[0, 0, 0], bad[1, 1, 1], bad[2, 2, 2], bad[3, 3, 0] = np.nan, np.inf, -1.0, -0.5
    write_raw("nonfinite.exr", bad)
    rooitou = SHARED_DATA / "latlong" / "rooitou_park_1k.hdr"
    if rooitou.is_file():
        data = rooitou.read_bytes()
    else:  # a self-made Radiance file, when the shared data are absent
        lp.save(lp.EnvMap.from_function(linear_radiance, "latlong", 256), work / "full.hdr")
        data = Path("full.hdr").read_bytes()
        Path("full.hdr").unlink()
    Path("truncated.hdr").write_bytes(data[: int(len(data) * 0.6)])
    return work


# case: (command line, words the message must contain, exit code); paths are relative
# to the work directory.  Click usage errors exit with 2 and print
# "Error: Invalid value for '--option': 'value' ..." after a usage line.
BAD = {
    "unknown input extension": ("convert in.foo out.exr --to cube", ("in.foo", ".foo"), 1),
    "unknown output extension": ("convert in.exr out.xyz --to cube", ("out.xyz", ".xyz"), 1),
    "missing file": ("convert missing.exr out.exr --to cube", ("missing.exr",), 1),
    "corrupt exr": ("convert random.exr out.exr --to cube", ("random.exr",), 1),
    "corrupt hdr": ("convert random.hdr out.exr --to cube", ("random.hdr",), 1),
    "truncated hdr": ("convert truncated.hdr out.exr --to cube", ("truncated.hdr", "truncated"), 1),
    "no projection fits 300x200": (
        "convert r300x200.exr out.exr --to cube",
        ("r300x200.exr", "300x200", "--from"),
        1,
    ),
    "300x200 as lat-long": (
        "convert r300x200.exr out.exr --from latlong --to cube",
        ("r300x200.exr", "300x200"),
        1,
    ),
    "square without --from": (
        "convert square.exr out.exr --to latlong",
        ("square.exr", "--from"),
        1,
    ),
    "size 1000000": ("convert in.exr out.exr --to latlong --size 1000000", ("1000000",), 1),
    "size 1000000 cube": ("convert in.exr out.exr --to cube --size 1000000", ("1000000",), 1),
    "size negative": ("convert in.exr out.exr --to cube --size -5", ("-5",), 1),
    "size text": ("convert in.exr out.exr --to cube --size big", ("big",), 1),
    "nan inf negative": (
        "convert nonfinite.exr out.exr --to cube",
        ("nonfinite.exr", "1 NaN", "1 +Inf", "2 negative", "--nonfinite"),
        1,
    ),
    "max memory 1M": (
        "convert in.exr out.exr --to latlong --size 4k --max-memory 1M",
        ("--max-memory", "--size"),
        1,
    ),
    "max memory text": ("convert in.exr out.exr --to cube --max-memory lots", ("lots",), 1),
    "rotate text": ("convert in.exr out.exr --to cube --rotate left", ("--rotate", "left"), 1),
    "rotate four numbers": ("convert in.exr out.exr --to cube --rotate 1,2,3,4", ("1,2,3,4",), 1),
    "rotate nan": ("convert in.exr out.exr --to cube --rotate nan,0,0", ("nan,0,0",), 1),
    "basis text": ("convert in.exr out.exr --to sphere --basis up,down", ("--basis", "up,down"), 1),
    "basis parallel": ("convert in.exr out.exr --to sphere --basis +y,-y", ("parallel",), 1),
    "cross 102x75 guessed": (
        "convert cross102x75.exr out.exr --to latlong",
        ("cross102x75.exr", "102x75"),
        1,
    ),
    "cross 102x75 as cube": (
        "convert cross102x75.exr out.exr --from cube --to latlong",
        ("cross102x75.exr", "102x75"),
        1,
    ),
    "cross 102x75 as hcross": (
        "convert cross102x75.exr out.exr --in-layout hcross --to latlong",
        ("cross102x75.exr", "102x75", "divisible by 4"),
        1,
    ),
    "faces missing": (
        "convert nope.exr out.exr --in-layout faces --to latlong",
        ("nope_px.exr",),
        1,
    ),
    "hdr cannot store half": (
        "convert in.exr out.hdr --to cube --dtype half",
        ("out.hdr", "half"),
        1,
    ),
    "output directory missing": (
        "convert in.exr no/such/dir/out.exr --to cube",
        ("no/such/dir",),
        1,
    ),
    "info missing": ("info missing.exr --json", ("missing.exr",), 1),
    "info corrupt": ("info random.exr", ("random.exr",), 1),
    "sky size 0": ("sky out.exr --size 0", ("0",), 1),
    "sky size 1000000": ("sky out.exr --size 1000000", ("1000000",), 1),
    "sky bad extension": ("sky out.txt --size 16", ("out.txt",), 1),
    "sky max memory": ("sky out.exr --size 4k --max-memory 1M", ("--max-memory",), 1),
    "pattern size 0": ("pattern out.exr --size 0", ("0",), 1),
    "pattern size 1000000": ("pattern out.exr --size 1000000 --to cube", ("1000000",), 1),
    "unknown in-convention": (
        "convert in.exr out.exr --to cube --in-convention maya",
        ("--in-convention", "maya"),
        2,
    ),
    "unknown out-convention": (
        "convert in.exr out.exr --to cube --out-convention maya",
        ("--out-convention", "maya"),
        2,
    ),
    "unknown projection --to": ("convert in.exr out.exr --to fisheye", ("--to", "fisheye"), 2),
    "unknown projection --from": (
        "convert in.exr out.exr --from fisheye --to cube",
        ("--from", "fisheye"),
        2,
    ),
    "unknown layout": (
        "convert in.exr out.exr --to cube --layout diamond",
        ("--layout", "diamond"),
        2,
    ),
    "unknown tonemap": (
        "convert in.exr out.png --to cube --tonemap filmic",
        ("--tonemap", "filmic"),
        2,
    ),
    "unknown nonfinite": (
        "convert in.exr out.exr --to cube --nonfinite drop",
        ("--nonfinite", "drop"),
        2,
    ),
    "missing --to": ("convert in.exr out.exr", ("--to",), 2),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_is_one_clear_error_and_leaves_nothing(cli, bad_files, case):
    command, words, code = BAD[case]
    before = listing(bad_files)
    rc, out, err = cli(*command.split())
    assert rc == code, (rc, err)
    assert "Traceback" not in err and "Traceback" not in out
    message = one_line(err)
    for word in words:
        assert word in message, (word, err)
    if code == 1:
        assert message.startswith("lightprobe: error: ")
        # a sentence, not a dump: one message, on one line
        assert err.count("lightprobe: error:") == 1 and len(message) < 400, err
        assert err.strip().splitlines()[-1].startswith("lightprobe: error: "), err
    else:
        assert "Error: " in err
    assert listing(bad_files) == before, "a failed run must leave no file behind"


@pytest.mark.parametrize(
    "argv",
    [
        pytest.param(
            ["convert", "in.exr", "out.exr", "--to", "cube", "--size", "0"],
        ),
        pytest.param(
            ["convert", "in.exr", "out.exr", "--to", "latlong", "--size", "0k"],
        ),
    ],
)
def test_convert_size_zero_is_refused(cli, work, argv):
    before = listing(work)
    rc, _, err = cli(*argv)
    assert rc == 1 and "0" in err
    assert listing(work) == before


@pytest.mark.parametrize("policy", ["zero", "clamp"])
def test_nonfinite_policies_repair_and_warn(cli, bad_files, policy):
    rc, _, err = cli(
        "convert",
        "nonfinite.exr",
        f"{policy}.exr",
        "--to",
        "latlong",
        "--size",
        32,
        "--nonfinite",
        policy,
        "--dtype",
        "float",
    )
    assert rc == 0, err
    message = one_line(err)
    assert "warning" in message and "1 NaN" in message and policy in message
    out = read_raw(f"{policy}.exr")
    assert out.shape == (16, 32, 3) and np.isfinite(out).all() and out.min() >= 0
    if policy == "clamp":  # +Inf becomes the largest finite value (1): nothing above it
        assert out.max() <= 1 + 1e-6
    rc, _, err = cli(
        "convert",
        "nonfinite.exr",
        "same.exr",
        "--to",
        "latlong",
        "--size",
        32,
        "--nonfinite",
        policy,
    )
    assert rc == 0, err


def test_max_memory_counts_building_the_plan(cli, work):
    """A 256 cube from the 64x32 map: its pixels need ~14 MB, building its plan
    several times that, so 50M refuses it, naming the plan."""
    args = ("convert", "in.exr", "big.exr", "--to", "cube", "--size", 256)
    rc, _, err = cli(*args, "--max-memory", "50M")
    assert rc == 1 and "a cube map of size 256 and its plan would need" in one_line(err), err
    assert not Path("big.exr").exists()
    rc, _, err = cli(*args, "--max-memory", "200M")
    assert rc == 0, err


def test_max_memory_allows_what_fits(cli, work):
    rc, _, err = cli(
        "convert", "in.exr", "ok.exr", "--to", "latlong", "--size", 64, "--max-memory", "8G"
    )
    assert rc == 0, err


def test_faces_layout_failure_leaves_no_partial_set(cli, work):
    """A failure while writing the fourth of six face files must not leave the first three."""
    Path("out").mkdir()
    Path("out/c_ny.exr").mkdir()  # the -Y face cannot be written: a directory is in the way
    before = listing(work)
    rc, _, err = cli(
        "convert", "in.exr", "out/c.exr", "--to", "cube", "--size", 8, "--layout", "faces"
    )
    assert rc == 1 and "c_ny.exr" in one_line(err)
    assert listing(work) == before


def test_error_is_a_single_line_even_when_long(cli, work):
    name = "a_rather_long_file_name_for_an_environment_map_of_the_studio_at_noon.foo"
    rc, _, err = cli("convert", name, "out.exr", "--to", "cube")
    assert rc == 1
    assert len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("name", ["map[red].exr", "map[/].exr"])
def test_file_names_with_brackets_are_printed_as_given(cli, work, name):
    rc, _, err = cli("convert", name, "out.exr", "--to", "cube")
    assert rc == 1
    assert name in one_line(err)


# -------------------------------------------------------------- real subprocesses


def _lightprobe() -> list[str]:
    exe = shutil.which("lightprobe")
    return [exe] if exe else [sys.executable, "-m", "lightprobe.cli"]


@pytest.mark.parametrize(
    "argv, code",
    [
        (["--version"], 0),
        (["convert", "in.exr", "out.exr", "--to", "cube", "--size", "8"], 0),
        (["convert", "missing.exr", "out2.exr", "--to", "cube"], 1),
        (["convert", "in.exr", "out2.exr", "--to", "fisheye"], 2),
        (["info", "random.exr", "--json"], 1),
    ],
)
def test_executable_exit_codes_and_no_traceback(bad_files, argv, code):
    proc = subprocess.run(
        [*_lightprobe(), *argv], capture_output=True, text=True, timeout=600, cwd=bad_files
    )
    assert proc.returncode == code, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    if code == 0 and argv[0] == "convert":
        assert lp.load(bad_files / "out.exr").shape == (6, 8, 8)
    if code == 1:
        assert proc.stderr.startswith("lightprobe: error: ")
    if code:
        assert not (bad_files / "out2.exr").exists()


def test_run_keeps_numba_from_scipy_blas_and_cffi(bad_files):
    # run() tells numba there is no BLAS and no cffi (each costs its first
    # kernel load time); the kernels load and run without them.  It leaves by
    # os._exit, so the check runs there.
    code = (
        "import os, sys; sys.argv = ['lightprobe', *sys.argv[1:]]\n"
        "leave = os._exit\n"
        "def check(code):\n"
        "    print(sorted(m for m in ('cffi', 'scipy.linalg') if sys.modules.get(m)), flush=True)\n"
        "    leave(code)\n"
        "os._exit = check\n"
        "from lightprobe.cli import run\n"
        "run()\n"
    )
    argv = ["convert", "in.exr", "out3.exr", "--to", "latlong", "--size", "16"]
    proc = subprocess.run(
        [sys.executable, "-c", code, *argv],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=bad_files,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"
    assert lp.load(bad_files / "out3.exr").shape == (1, 8, 16)


@pytest.mark.parametrize("bad", ["-z", "-z,+z", "q,w", "1,2,3,4,5,nan"])
def test_bad_basis_is_one_clear_error(tmp_path, capsys, bad):
    import lightprobe as lp

    lp.save(lp.sky(64), tmp_path / "s.exr", dtype="float")
    out = tmp_path / "o.exr"
    rc = main(["convert", str(tmp_path / "s.exr"), str(out), "--to", "sphere", "--basis", bad])
    err = capsys.readouterr().err
    assert rc == 1 and "basis" in err and "Traceback" not in err
    assert not out.exists()


def test_prefilter_to_another_projection_and_layout(cli, work):
    rc, _, err = cli("prefilter", "in.exr", "cube", "--size", 16, "--levels", 2)
    assert rc == 0, err
    rc, _, err = cli("prefilter", "in.exr", "ll", "--size", 16, "--levels", 2, "--to", "latlong")
    assert rc == 0, err
    manifest = json.loads((work / "ll" / "manifest.json").read_text())
    assert (manifest["projection"], manifest["layout"]) == ("latlong", None)
    from lightprobe.lighting.prefilter import prefilter

    # Each level is the lobe at its own texel centres (not its cube level
    # resampled): what the API gives for that projection, in half floats.
    want, _ = prefilter(lp.load(work / "in.exr"), size=16, levels=2, projection="latlong")
    for lv, w in zip(manifest["levels"], want, strict=True):
        got = lp.load(work / "ll" / lv["file"])
        assert got.projection.name == "latlong" and list(got.pixels.shape) == lv["shape"]
        np.testing.assert_allclose(got.pixels, w.pixels, rtol=2e-3, atol=1e-4)
    rc, _, err = cli("prefilter", "in.exr", "f", "--size", 16, "--levels", 2, "--layout", "faces")
    assert rc == 0, err
    manifest = json.loads((work / "f" / "manifest.json").read_text())
    assert manifest["layout"] == "faces"
    assert all(len(lv["files"]) == 6 for lv in manifest["levels"])
    assert all((work / "f" / f).exists() for lv in manifest["levels"] for f in lv["files"])


@pytest.mark.parametrize(
    "args",
    [
        ("convert", "in.exr", "out.exr", "--to", "latlong"),
        ("prefilter", "in.exr", "out.exr", "--size", 16, "--to", "sphere"),
        ("sky", "out.exr", "--size", 64),
    ],
)
def test_layout_for_a_map_that_is_no_cube_is_refused_before_any_work(cli, work, args):
    rc, _, err = cli(*args, "--layout", "vcross")
    assert rc == 1
    assert "--layout vcross is for cube outputs" in err and "Traceback" not in err
    assert not (work / "out.exr").exists()


def test_save_refuses_a_layout_for_a_map_that_is_no_cube(tmp_path):
    env = lp.EnvMap.from_function(linear_radiance, "latlong", 16)
    with pytest.raises(lp.LightprobeError, match="'hcross' is for cube maps, not a latlong map"):
        lp.save(env, tmp_path / "x.exr", layout="hcross")
    assert not (tmp_path / "x.exr").exists()


def test_prefilter_manifest_names_the_layout_the_convention_writes(cli, work):
    rc, _, err = cli(
        "prefilter", "in.exr", "pf", "--size", 16, "--levels", 1, "--out-convention", "skylibs"
    )
    assert rc == 0, err
    manifest = json.loads((work / "pf" / "manifest.json").read_text())
    assert (manifest["layout"], manifest["convention"]) == ("vcross", "skylibs")
    assert read_raw(work / "pf" / "level_00.exr").shape == (64, 48, 3)  # a vertical cross


def test_demo_again_into_its_folder_replaces_it(tmp_path):
    """The demo lists its set in manifest.json, so a second run into the same
    folder replaces the first (the README's quick start, typed twice)."""
    from lightprobe.demo import run_demo

    out = tmp_path / "demo"
    for _ in range(2):
        lines = list(run_demo(out, size=64))
        assert "contact sheet" in lines[-1]
    manifest = json.loads((out / "manifest.json").read_text())
    assert set(manifest["files"]) == set(os.listdir(out)) - {"manifest.json"}
    (out / "mine.txt").write_text("not the demo's")
    with pytest.raises(lp.LightprobeError, match="mine.txt"):
        list(run_demo(out, size=64))


# ------------------------------------------------------- first contact: what a newcomer meets


def test_usage_errors_exit_2_with_the_usage_text(cli, work):
    rc, _, err = cli("convert", "in.exr", "out.exr", "--to", "cubemap")
    assert rc == 2 and "Usage:" in err and "cubemap" in err
    assert not (work / "out.exr").exists()


def test_default_sizes_are_powers_of_two_near_the_texel_count():
    cube, ll, sphere = (lp.get_projection(n) for n in ("cube", "latlong", "sphere"))
    k1 = lp.EnvMap(np.zeros((1, 512, 1024, 1), np.float32), ll)
    assert k1.matched_size(cube) == 296 and k1.default_size(cube) == 256
    ball = lp.EnvMap(np.zeros((1, 512, 512, 1), np.float32), sphere)
    assert ball.default_size(ll) == 512  # 642 would keep the texel count
    assert ball.default_size(sphere) == ball.matched_size(sphere)  # no GPU wants those pow2
    octa = lp.get_projection("octahedral")
    s, m = k1.default_size(octa), k1.matched_size(octa)
    assert s & (s - 1) == 0 and s != m and 0.5 <= (s / m) ** 2 <= 2


def test_render_says_which_outputs_exposure_applies_to(cli, work):
    args = ("render", "in.exr")
    rc, _, err = cli(*args, "r.exr", "--size", "16x16")
    assert rc == 0, err
    assert "linear radiance, unscaled" in err and "EV" not in err
    rc, _, err = cli(*args, "r.png", "--size", "16x16")
    assert rc == 0 and "EV (auto)" in err, err


def test_half_float_clamp_warning_names_the_option(cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    px = np.ones((16, 32, 3), np.float32)
    px[4, 5] = 1e5
    lp.save(lp.EnvMap.from_array(px, "latlong"), tmp_path / "sun.exr", dtype="float")
    rc, _, err = cli("convert", "sun.exr", "half.exr", "--to", "latlong", "--size", 32)
    assert rc == 0, err
    assert "--dtype float" in err and "dtype='float'" not in err
    rc, out, _ = cli("convert", "--help")
    assert rc == 0 and "--dtype float" in " ".join(out.split())


def test_an_8bit_input_warns_once_where_it_lights(cli, work):
    lp.save(lp.load("in.exr"), work / "ldr.png")
    rc, _, err = cli("convert", "ldr.png", "back.exr", "--to", "cube", "--size", 8)
    assert rc == 0 and err.count("8-bit") == 1, err
    rc, _, err = cli("convert", "ldr.png", "again.png", "--to", "cube", "--size", 8)
    assert rc == 0 and "8-bit" not in err, err
