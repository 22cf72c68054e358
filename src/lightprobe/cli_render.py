"""``lightprobe render``: environment-mapped objects, one object or a scene file.

:mod:`lightprobe.cli` registers ``render`` from here.  The command reuses the
option bundles of :mod:`lightprobe.cli`, so it is built on first access
(a module ``__getattr__``): ``python -m lightprobe.cli`` runs cli.py once as
``__main__`` and imports it again as ``lightprobe.cli``, and an import of
cli at the top of this module would then find this one half-initialised.
"""

from __future__ import annotations

import time
from functools import cache

import click
import numpy as np

from .errors import LightprobeError
from .tonemap import TONEMAPS, auto_exposure

_RENDER_OPTIONS = ("size", "spp", "shading", "background", "exposure", "bounces")


def _vec(name: str, text: str) -> tuple[float, float, float]:
    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError:
        v = ()
    if len(v) != 3 or not all(np.isfinite(v)):
        raise LightprobeError(f"--{name} expects x,y,z, got {text!r}")
    return v


def _exposure(value, image: np.ndarray) -> float:
    """Stops: a number, or ``auto``: the log-average (Reinhard's key) luminance to 0.18."""
    if str(value).strip().lower() != "auto":
        try:
            return float(value)
        except ValueError:
            raise LightprobeError(f"--exposure expects stops or auto, got {value!r}") from None
    return auto_exposure(image)


_CMDLINE = click.core.ParameterSource.COMMANDLINE


def _looks(ldr: bool, ev: float, exposure, tonemap: str) -> str:
    """What the written file holds: an LDR file's exposure and tone map, or
    linear values that no exposure touched."""
    if ldr:
        how = "auto" if str(exposure).strip().lower() == "auto" else "given"
        return f"exposure {ev:+.1f} EV ({how}), {tonemap} tone map, sRGB"
    return "linear radiance, unscaled: exposure applies to PNG/JPEG outputs only"


def _environment(spec: str | None, reading, env_opts: dict | None = None):
    from .cli import step
    from .generate import sky

    opts = dict(env_opts or {})
    spec = opts.pop("map", spec or "sky")
    rot = opts.pop("rotate", None)
    if spec == "sky":
        with step("generating the sky"):
            env = sky(1024, **opts)
    else:
        env = reading.load(spec, lighting=True)
    return env.rotate(*rot) if rot else env


def __getattr__(name: str):
    if name == "render":
        return _command()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@cache
def _command() -> click.Command:
    """The ``render`` command (see the module docstring for why it is built late)."""
    from .cli import _common_in, say, scene_options, step

    @click.command("render")
    @click.argument("paths", nargs=-1, metavar="ENV OUT")
    @click.option("--scene", "scene_file", type=click.Path(dir_okay=False), help="A scene file.")
    @scene_options
    @click.option("--size", default="512x512", show_default=True, help="WxH pixels.")
    @click.option("--spp", type=int, default=1, show_default=True, help="Samples per pixel (k²).")
    @click.option("--background", default="env", show_default=True, help="env or a colour.")
    @click.option(
        "--exposure",
        default="auto",
        show_default=True,
        help="Stops for LDR output; auto keys the image's log-average luminance to 0.18.",
    )
    @click.option(
        "--tonemap", type=click.Choice(sorted(TONEMAPS)), default="aces", show_default=True
    )
    @click.option(
        "--dtype", type=click.Choice(["half", "float"]), help="EXR sample type (default half)."
    )
    @click.option("--bounces", type=int, default=1, show_default=True, help="Dynamic cube passes.")
    @click.option("--reference", type=int, help="Monte Carlo ground truth with SPP samples.")
    @click.option(
        "--fit/--no-fit",
        default=None,
        help="Move the camera back along its view so the object's bounding sphere fills the "
        "view (default: on for a mesh file given without --eye or --target).",
    )
    @_common_in
    @click.pass_context
    def render(
        ctx,
        paths,
        scene_file,
        obj,
        material,
        fresnel,
        ior,
        tint,
        normal_map,
        normals,
        detail,
        shading,
        eye,
        target,
        up,
        fov,
        size,
        spp,
        background,
        exposure,
        tonemap,
        dtype,
        bounces,
        reference,
        fit,
        reading,
    ):
        """Render environment-mapped objects: ENV (a map or 'sky') to OUT, or --scene FILE [OUT].

        EXR output is linear radiance in half floats (--dtype float for more range);
        PNG/JPEG output gets --exposure, the tone map and the sRGB curve.
        """
        from .budget import render_bytes
        from .io.images import check_memory, stored_dtype, write_image
        from .render.camera import Camera, fit_sphere
        from .render.materials import parse_color, parse_material
        from .render.mesh import BUILTINS, get_mesh
        from .render.normalmap import get_normal_map
        from .render.renderer import Instance, Scene, check_spp
        from .render.renderer import render as draw
        from .render.scene import load_scene, parse_size
        from .render.shading import Lighting

        given = {
            k
            for k in _RENDER_OPTIONS
            if ctx.get_parameter_source(k) == click.core.ParameterSource.COMMANDLINE
        }
        opts = {
            "size": parse_size(size),
            "spp": spp,
            "shading": shading,
            "exposure": exposure,
            "bounces": bounces,
            "background": None if background == "env" else parse_color(background, "--background"),
        }
        if scene_file:
            if len(paths) > 1:
                raise LightprobeError(
                    "with --scene, give at most OUT (the environment is in the file)"
                )
            sf = load_scene(scene_file)
            out = paths[0] if paths else sf.output
            if out is None:
                raise LightprobeError(
                    f"{scene_file}: no output given (OUT or output = ... in the file)"
                )
            opts = {**opts, **{k: v for k, v in sf.render.items() if k not in given}}
            env = _environment(None, reading, sf.environment)
            objects, camera = sf.objects, sf.camera
            dyn_size = int(sf.render.get("dynamic_size", 128))
        else:
            if len(paths) != 2:
                raise LightprobeError("give ENV OUT (ENV a map file or 'sky'), or --scene FILE")
            spec, out = paths
            check_spp(spp)  # the options first: a bad one is refused before the sky is made
            mat = parse_material(material, fresnel=fresnel, ior=ior, tint=tint)
            mesh = get_mesh(obj, normals, detail)
            objects = [Instance(mesh, mat, normal_map=get_normal_map(normal_map))]
            camera = Camera(_vec("eye", eye), _vec("target", target), _vec("up", up), fov)
            if fit is None:  # a file's mesh can be anywhere: frame it unless a camera is given
                placed = any(ctx.get_parameter_source(k) == _CMDLINE for k in ("eye", "target"))
                fit = obj not in BUILTINS and not placed
            if fit:
                w, h = opts["size"]
                camera = fit_sphere(camera, *mesh.bounding_sphere(), w / h)
            env = _environment(spec, reading)
            dyn_size = 128
        w, h = opts["size"]
        check_memory(
            render_bytes(w, h, int(opts["spp"])),
            what=f"rendering {w}x{h} at {opts['spp']} spp",
            hint="choose a smaller --size or --spp",
        )
        scene = Scene(objects, Lighting(env), camera, opts["background"])
        kw = dict(
            spp=int(opts["spp"]),
            shading=opts["shading"],
            bounces=int(opts["bounces"]),
            dynamic_size=dyn_size,
        )
        t = time.perf_counter()
        with step(f"rendering {w}x{h}"):
            image = draw(scene, w, h, **kw)
        took = time.perf_counter() - t
        if reference:
            with step(f"reference: {reference} samples per point"):
                t = time.perf_counter()
                ref = draw(scene, w, h, reference=reference, **kw)
                took_ref = time.perf_counter() - t
            diff = float(np.mean(np.abs(ref - image)) / max(float(np.mean(np.abs(ref))), 1e-30))
            say(
                f"split sum vs reference ({reference} spp): mean |difference| = {100 * diff:.2f}% "
                f"of the mean (reference in {took_ref:.1f} s, split sum in {took:.2f} s)"
            )
            image = ref
        ldr = stored_dtype(out, dtype) in ("uint8", "uint16")
        ev = _exposure(opts["exposure"], image) if ldr else 0.0
        write_image(out, image, exposure=ev, tonemap=tonemap, dtype=dtype)
        looks = _looks(ldr, ev, opts["exposure"], tonemap)
        say(f"wrote {out} ({w}x{h}, {opts['spp']} spp, rendered in {took * 1e3:.0f} ms; {looks})")

    return render
