"""Progress reports: the listener's scope, spans, and the long loops that report."""

import subprocess
import sys
import threading

import numpy as np

import lightprobe as lp
from lightprobe import progress
from lightprobe import resample as rs
from lightprobe.lighting.prefilter import prefilter
from lightprobe.projections import Cube, LatLong


def test_report_without_a_listener_does_nothing():
    progress.report(0.5)  # no error, nothing to call


def test_reporting_span_and_clamping():
    seen = []
    with progress.reporting(seen.append):
        progress.report(0.25)
        with progress.span(0.5, 0.7):
            progress.report(0.5)
            with progress.span(0.0, 0.5):  # nested: half of that part
                progress.report(1.0)
        progress.report(2.0)
    progress.report(0.9)  # the listener is gone again
    np.testing.assert_allclose(seen, [0.25, 0.6, 0.6, 1.0])


def test_each_thread_has_its_own_listener():
    seen, other = [], []
    with progress.reporting(seen.append):
        t = threading.Thread(target=lambda: other.append(progress._LISTENER.get()))
        t.start()
        t.join()
    assert other == [None]


def test_plan_build_reports_the_rows_built(monkeypatch):
    monkeypatch.setattr(rs, "_GROUP", 2000)  # many groups of rows
    seen = []
    with progress.reporting(seen.append):
        rs._build_plan(LatLong(), (1, 64, 128), Cube(), (6, 16, 16), rs._key(np.eye(3)), rs.KMAX)
    assert len(seen) > 3
    assert np.all(np.diff(seen) > 0) and seen[-1] == 1.0


def test_prefilter_reports_its_levels():
    env = lp.EnvMap.from_function(lambda d: 1 + d[..., :1] ** 2, "latlong", 64)
    seen = []
    with progress.reporting(seen.append):
        prefilter(env, size=16, levels=4)
    assert np.all(np.diff(seen) >= 0) and seen[-1] == 1.0
    assert {0.25, 0.5, 0.75} <= set(seen)


def test_bake_reports_up_to_done(tmp_path):
    from lightprobe.bake import bake

    env = lp.EnvMap.from_function(lambda d: 1 + d[..., :1] ** 2, "latlong", 64)
    seen = []
    with progress.reporting(seen.append):
        bake(env, tmp_path / "out", preset="gltf", size=16)
    assert np.all(np.diff(seen) >= 0) and seen[-1] == 1.0
    assert any(0 < f < 0.8 for f in seen)  # the prefilter's levels


def test_a_command_off_a_terminal_imports_neither_rich_nor_pillow(tmp_path):
    path = tmp_path / "in.exr"
    lp.save(lp.EnvMap.from_function(lambda d: 1 + d[..., :1] ** 2, "latlong", 32), path)
    code = (
        "import sys; from lightprobe.cli import main; "
        f"rc = main(['convert', {str(path)!r}, {str(tmp_path / 'out.exr')!r}, '--to', 'cube']); "
        "print(rc, 'rich' in sys.modules, 'PIL' in sys.modules)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert r.stdout.split() == ["0", "False", "False"], r.stderr


def test_reference_render_reports_its_parts_and_keeps_its_streams(monkeypatch):
    """The Monte Carlo reference shades in parts and reports after each; point
    i keeps the random stream of (seed, i), so the parts change nothing."""
    from lightprobe.render import reference as rr
    from lightprobe.render.camera import Camera
    from lightprobe.render.materials import Material
    from lightprobe.render.mesh import builtin
    from lightprobe.render.raster import transform_matrix
    from lightprobe.render.renderer import Instance, Scene, render
    from lightprobe.render.shading import Lighting

    env = lp.EnvMap.from_function(lambda d: 1 + np.maximum(d[..., 1:2], 0) * 4, "latlong", 32)
    objects = [  # a glossy sphere and a diffuse cube beside it: two parts of the shading
        Instance(
            builtin("sphere"), Material("plastic", roughness=0.4), transform_matrix((-1, 0, 0))
        ),
        Instance(builtin("cube"), Material("diffuse"), transform_matrix((1.2, 0, 0), None, 0.7)),
    ]
    scene = Scene(objects, Lighting(env), Camera(eye=(0, 0, 5)))
    whole = render(scene, 24, 24, reference=8)
    monkeypatch.setattr(rr, "_PART_SAMPLES", 8 * 37)  # parts of 37 points
    seen = []
    with progress.reporting(seen.append):
        parts = render(scene, 24, 24, reference=8)
    np.testing.assert_array_equal(parts, whole)
    assert len(seen) > 5 and np.all(np.diff(seen) > 0) and seen[-1] == 1.0
