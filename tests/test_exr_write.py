"""The own OpenEXR writer (lightprobe.io.exr): what OpenImageIO and the OpenEXR
library read back from it is what was written, bit for bit, with the header
OpenImageIO writes, and a failed write leaves nothing behind."""

import struct
from pathlib import Path

import numpy as np
import OpenEXR
import OpenImageIO as oiio
import pytest

from lightprobe.errors import LightprobeError
from lightprobe.io import exr, images


def _pixels(h, w, c, seed=0):
    """Signed values over many magnitudes, with NaN, ±Inf, zeros and denormals."""
    rng = np.random.default_rng(seed)
    a = (rng.standard_normal((h, w, c)) * 10.0 ** rng.integers(-6, 4, (h, w, c))).astype(np.float32)
    a.flat[:: max(a.size // 7, 1)] = 0.0
    a.flat[0], a.flat[-1] = np.nan, np.inf
    if a.size > 2:
        a.flat[1] = -np.inf
    if a.size > 3:
        a.flat[2] = 3e-8  # a half denormal
    return a


def _oiio(path):
    buf = oiio.ImageBuf(str(path))
    return buf.get_pixels(oiio.FLOAT), buf.spec()


@pytest.mark.parametrize("channels", [1, 2, 3, 4])
@pytest.mark.parametrize("dtype", ["half", "float"])
@pytest.mark.parametrize("h, w", [(1, 1), (15, 7), (16, 16), (37, 20)])
def test_pixels_read_back_bit_for_bit_by_both_readers(tmp_path, channels, dtype, h, w):
    a = _pixels(h, w, channels)
    stored = a.astype(np.float16) if dtype == "half" else a
    path = tmp_path / "m.exr"
    images.write_image(path, a, dtype=dtype)
    got, spec = _oiio(path)
    assert spec.channelnames == exr.NAMES[channels]
    assert spec.format == (oiio.HALF if dtype == "half" else oiio.FLOAT)
    assert np.array_equal(got, stored.astype(np.float32), equal_nan=True)
    f = OpenEXR.File(str(path), separate_channels=True)
    for i, name in enumerate(exr.NAMES[channels]):
        plane = f.channels()[name].pixels
        assert plane.dtype == stored.dtype
        assert plane.tobytes() == np.ascontiguousarray(stored[..., i]).tobytes(), name


def _header(path):
    return {k: v for k, v in OpenEXR.File(str(path)).header().items() if k != "capDate"}


@pytest.mark.parametrize("envmap", [None, "latlong", "cube"])
def test_the_header_is_the_one_openimageio_writes(tmp_path, envmap):
    a = _pixels(48, 32, 3)
    ours, theirs = tmp_path / "ours.exr", tmp_path / "theirs.exr"
    images.write_image(ours, a, attributes={"envmap": envmap})
    images.write_image(theirs, a, attributes={"envmap": envmap, "lightprobe:oiio": 1})  # OIIO
    mine, want = _header(ours), _header(theirs)
    want.pop("lightprobe:oiio")
    want.pop("openexr:levelmode", None)  # OpenImageIO's own hint, leaked into its file
    assert mine.keys() == want.keys()
    for k in mine:
        assert repr(mine[k]) == repr(want[k]), k
    assert "capDate" in OpenEXR.File(str(ours)).header()
    assert images.read_image(ours).attributes.get("envmap") == envmap
    assert np.array_equal(_oiio(ours)[0], _oiio(theirs)[0], equal_nan=True)


def _raw_channels(path) -> list[str]:
    """The channel names in the order the file's header lists them (no library:
    OpenEXR's own readers sort them, so they cannot tell)."""
    raw = Path(path).read_bytes()
    at = 8
    while raw[at] != 0:
        name, kind, rest = raw[at:].split(b"\0", 2)
        size = int.from_bytes(rest[:4], "little")
        value = rest[4 : 4 + size]
        at += len(name) + len(kind) + 2 + 4 + size
        if name == b"channels":
            names, i = [], 0
            while value[i] != 0:  # each: name, NUL, then 16 bytes of type and sampling
                end = value.index(b"\0", i)
                names.append(value[i:end].decode())
                i = end + 1 + 16
            return names
    raise AssertionError("no channel list")


@pytest.mark.parametrize("channels", [1, 2, 3, 4])
def test_the_channel_list_is_in_the_order_openimageio_writes(tmp_path, channels):
    # The data is stored by sorted channel names; a list in another order reads
    # back swapped in readers that take it as written (three.js's EXRLoader).
    a = _pixels(8, 4, channels)
    ours, theirs = tmp_path / "ours.exr", tmp_path / "theirs.exr"
    images.write_image(ours, a)
    images.write_image(theirs, a, attributes={"lightprobe:oiio": 1})  # OIIO
    assert _raw_channels(ours) == _raw_channels(theirs) == sorted(_raw_channels(theirs))


def test_blocks_that_do_not_shrink_are_stored_as_they_are(tmp_path):
    """Random float32 bits do not deflate: such a block is stored raw, and read back."""
    rng = np.random.default_rng(5)
    a = rng.integers(0, 2**32, (20, 16, 3), dtype=np.uint64).astype(np.uint32).view(np.float32)
    path = tmp_path / "noise.exr"
    exr.write(path, a)
    data = path.read_bytes()
    sizes = [(y1 - y0) * 16 * 3 * 4 for y0, y1 in exr.block_spans(20)]
    start = 8 + len(exr.header(16, 20, exr.NAMES[3], 2, None))
    offsets = struct.unpack_from(f"<{len(sizes)}Q", data, start)
    for i, (o, s) in enumerate(zip(offsets, sizes, strict=True)):
        assert struct.unpack_from("<ii", data, o) == (i * exr.LINES, s)  # raw: uncompressed size
    f = OpenEXR.File(str(path), separate_channels=True)
    for i, name in enumerate("RGB"):
        assert f.channels()[name].pixels.tobytes() == np.ascontiguousarray(a[..., i]).tobytes()


def _undated(data: bytes) -> bytes:
    """A file's bytes with its ``capDate`` value blanked."""
    at = data.index(b"capDate\0string\0") + len(b"capDate\0string\0") + 4
    return data[:at] + b"?" * 19 + data[at + 19 :]


def test_the_file_does_not_depend_on_the_thread_count(tmp_path):
    a = _pixels(100, 64, 3).astype(np.float16)
    one, many = tmp_path / "1.exr", tmp_path / "4.exr"
    exr.write(one, a, threads=1)
    exr.write(many, a, threads=4)
    assert _undated(one.read_bytes()) == _undated(many.read_bytes())


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "out.exr"
    path.write_bytes(b"old")

    def fail(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(exr, "deflate", fail)
    with pytest.raises(LightprobeError, match="out.exr: cannot write"):
        images.write_image(path, _pixels(40, 8, 3))
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.exr"]


def test_a_bad_envmap_is_refused_naming_the_file(tmp_path):
    with pytest.raises(LightprobeError, match="envmap must be 'latlong', 'cube' or None"):
        images.write_image(tmp_path / "x.exr", _pixels(4, 4, 3), attributes={"envmap": "sphere"})
    assert list(tmp_path.iterdir()) == []


def test_a_real_map_compresses_as_openimageio_does(tmp_path, shared_data):
    """On a real map the file is within 15 % of OpenImageIO's default ZIP size
    (zlib's run-length strategy against OpenEXR's default level)."""
    src = shared_data / "latlong" / "rooitou_park_1k.hdr"
    if not src.exists():
        pytest.skip(f"{src} not found")
    cross = np.minimum(images.read_image(src).pixels[:, :1024], 6e4)  # a half-float sun
    ours, theirs = tmp_path / "ours.exr", tmp_path / "theirs.exr"
    images.write_image(ours, cross)
    images.write_image(theirs, cross, attributes={"lightprobe:oiio": 1})
    assert abs(ours.stat().st_size / theirs.stat().st_size - 1) < 0.15
    assert np.array_equal(_oiio(ours)[0], _oiio(theirs)[0])


@pytest.mark.parametrize("layout", ["hcross", "vcross", "hstrip", "vstrip"])
def test_layout_rows_are_the_packed_image_band_by_band(layout):
    from lightprobe.io.layouts import faces_to_layout, layout_rows

    faces = _pixels(6 * 9, 9, 3, seed=3).reshape(6, 9, 9, 3)
    whole = faces_to_layout(faces, layout)
    shape, rows = layout_rows(faces, layout, np.float16)
    assert shape == whole.shape
    for step in (16, 5, 1):
        bands = [rows(y, min(shape[0], y + step)) for y in range(0, shape[0], step)]
        got = np.concatenate(bands)
        assert got.dtype == np.float16
        assert got.view(np.uint16).tobytes() == whole.astype(np.float16).view(np.uint16).tobytes()


def test_a_saved_cube_is_written_from_its_faces_never_packed_whole(tmp_path, monkeypatch):
    """The EXR of a cube holds the packed cross's half values, bit for bit, and
    no whole cross is made (only bands of a block's 16 rows)."""
    from lightprobe import EnvMap, save
    from lightprobe.io import layouts

    faces = np.abs(_pixels(6 * 40, 40, 3, seed=4)).reshape(6, 40, 40, 3)
    faces[~np.isfinite(faces)] = 1.0
    want = layouts.faces_to_layout(faces, "hcross").astype(np.float16)
    made = []
    real = layouts.layout_rows

    def spy(*a, **k):
        shape, rows = real(*a, **k)

        def band(y0, y1):
            made.append(y1 - y0)
            return rows(y0, y1)

        return shape, band

    monkeypatch.setattr(images, "layout_rows", spy)
    save(EnvMap.from_array(faces, "cube"), tmp_path / "c.exr")
    assert made and max(made) <= exr.LINES and sum(made) == want.shape[0]
    got = oiio.ImageBuf(str(tmp_path / "c.exr")).get_pixels(oiio.HALF)
    assert got.view(np.uint16).tobytes() == want.view(np.uint16).tobytes()
