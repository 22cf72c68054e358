"""The ``lightprobe`` command: thin click commands over the library.

User errors (:class:`LightprobeError`) print one line and exit with status 1;
click's usage errors exit with 2.  Nothing here computes; it parses, calls
the API, and reports.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import re
import sys
import time
import warnings
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import click
import numpy as np

from . import __version__, notices, progress
from .envmap import EnvMap
from .errors import LightprobeError, LightprobeWarning
from .frames import CONVENTIONS, parse_rotation
from .io.layouts import LAYOUTS
from .io.maps import cube_layout, load, save
from .io.pixelformats import FORMATS as PIXEL_FORMATS
from .projections import PROJECTIONS, get_projection
from .sky import SUN_AZIMUTH, SUN_ELEVATION, TURBIDITY
from .tonemap import TONEMAPS

_PROJ = click.Choice(sorted(PROJECTIONS), case_sensitive=False)
_CONV = click.Choice(sorted(CONVENTIONS), case_sensitive=False)
_LAYOUT = click.Choice([*sorted(LAYOUTS), "faces", "openexr"], case_sensitive=False)


def parse_size(text: str | None) -> int | None:
    """``"512"`` or ``"2k"`` (= 2048) to an integer; None stays None."""
    if text is None:
        return None
    m = re.fullmatch(r"\s*(\d+)\s*([kK]?)\s*", str(text))
    if not m:
        raise LightprobeError(f"--size expects a number of texels like 512 or 2k, got {text!r}")
    return int(m.group(1)) * (1024 if m.group(2) else 1)


def parse_bytes(text: str | None) -> int | None:
    """``"8G"``, ``"512M"`` or a byte count."""
    if text is None:
        return None
    m = re.fullmatch(r"\s*([\d.]+)\s*([kKmMgGtT]?)i?[bB]?\s*", text)
    if not m:
        raise LightprobeError(f"--max-memory expects a size like 8G or 512M, got {text!r}")
    scale = {"": 1, "k": 2**10, "m": 2**20, "g": 2**30, "t": 2**40}[m.group(2).lower()]
    return int(float(m.group(1)) * scale)


_AXES = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}


def parse_basis(text: str | None) -> dict:
    """``"-z,+y"`` (forward, up as signed axes) or six numbers ``fx,fy,fz,ux,uy,uz``."""
    if not text:
        return {}
    parts = [p.strip().lower() for p in text.split(",")]
    try:
        if len(parts) == 2 and all(re.fullmatch(r"[+-]?[xyz]", p) for p in parts):
            vecs = [np.multiply(-1 if p[0] == "-" else 1, _AXES[p[-1]]) for p in parts]
        elif len(parts) == 6:
            nums = [float(p) for p in parts]
            vecs = [nums[:3], nums[3:]]
        else:
            raise ValueError
    except ValueError:
        raise LightprobeError(
            f"--basis expects forward,up as signed axes (e.g. -z,+y) or six numbers, got {text!r}"
        ) from None
    return {"forward": tuple(map(float, vecs[0])), "up": tuple(map(float, vecs[1]))}


def say(text: str, **style) -> None:
    """A line on stderr; ``style`` (click's ``fg``, ``bold``...) shows on a terminal only."""
    click.secho(text, err=True, **style)


@contextmanager
def step(what: str):
    """On a terminal, show a step that may take a while: a bar filled by what
    the library reports (:mod:`lightprobe.progress`; building a plan,
    prefiltering), a pulse until it reports.  rich is imported only then: a
    command in a pipeline or a batch never loads it."""
    if not sys.stderr.isatty():
        yield
        return
    from rich.console import Console
    from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    console = Console(stderr=True, highlight=False, markup=False)
    text = TextColumn("{task.description}", markup=False)  # a path may hold [ or {
    columns = (SpinnerColumn(), text, BarColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=True) as bar:
        task = bar.add_task(what, total=None)
        with progress.reporting(lambda f: bar.update(task, total=1.0, completed=f)):
            yield


def _out_projection(name: str, basis: dict):
    return (
        get_projection(name, **basis)
        if basis and name in ("sphere", "angular")
        else (get_projection(name))
    )


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="lightprobe")
def cli() -> None:
    """Environment maps: convert, inspect, generate."""


@dataclass(frozen=True)
class Reading:
    """How to read IN: the shared input options of every command."""

    src: str | None
    in_layout: str | None
    in_convention: str | None
    in_basis: str | None
    nonfinite: str

    def load(
        self,
        path,
        nonfinite: str | None = None,
        max_memory: str | None = None,
        lighting: bool = False,
    ) -> EnvMap:
        """Read ``path``; ``max_memory`` is the --max-memory text, if the command has one;
        ``lighting``: the map lights something (an 8-bit file warns, see :func:`load`)."""
        with step(f"reading {path}"), _reading_flags():
            return load(
                path,
                self.src,
                layout=self.in_layout,
                convention=self.in_convention,
                nonfinite=nonfinite or self.nonfinite,
                basis=parse_basis(self.in_basis),
                max_memory=parse_bytes(max_memory),
                lighting=lighting,
            )


#: The options of the reading bundle, by the parameter of :func:`load` they set.
_READING_FLAGS = {"layout": "--in-layout", "projection": "--from", "basis": "--in-basis"}


@contextmanager
def _reading_flags():
    """Errors of :func:`load` name its parameters: say them as the reading options."""
    try:
        yield
    except LightprobeError as e:
        e.flags = {**_READING_FLAGS, **getattr(e, "flags", {})}
        raise


@dataclass(frozen=True)
class Writing:
    """How to write outputs: the shared output options."""

    layout: str | None
    out_convention: str | None
    exposure: float
    tonemap: str
    dtype: str | None
    max_memory: str | None

    def check(self, projection: str) -> None:
        """Refuse, before any work, options that cannot apply to a ``projection`` output."""
        if self.layout and projection not in ("cube", "isocube"):
            raise LightprobeError(
                f"--layout {self.layout} is for cube outputs, and this one is {projection}"
            )

    def save(self, env: EnvMap, out, dtype: str | None = None, **texture) -> list:
        """Write ``env``; ``texture``: ``format`` and ``mips`` of a .ktx2/.ktx/.dds output."""
        from .io.images import refuse_nonfinite

        refuse_nonfinite(env.faces, str(out))  # a result can overflow where its input did not
        with step(f"writing {out}"):
            return save(
                env,
                out,
                layout=self.layout,
                convention=self.out_convention,
                exposure=self.exposure,
                tonemap=self.tonemap,
                dtype=self.dtype or dtype,
                max_memory=parse_bytes(self.max_memory),
                **texture,
            )


def _bundle(cls, name, options):
    """Apply click ``options`` and hand the command one ``cls`` as ``name``."""
    fields = [f.name for f in dataclasses.fields(cls)]

    def decorate(f):
        @functools.wraps(f)
        def command(*args, **kwargs):
            kwargs[name] = cls(**{k: kwargs.pop(k) for k in fields})
            return f(*args, **kwargs)

        for option in reversed(options):
            command = option(command)
        return command

    return decorate


_common_in = _bundle(
    Reading,
    "reading",
    [
        click.option("--from", "src", type=_PROJ, help="Input projection (guessed if omitted)."),
        click.option("--in-layout", type=_LAYOUT, help="Input cube layout (guessed)."),
        click.option("--in-convention", type=_CONV, help="Convention of the tool that wrote IN."),
        click.option("--in-basis", help="Sphere/angular input basis: forward,up (e.g. -z,+y)."),
        click.option(
            "--nonfinite",
            type=click.Choice(["error", "zero", "clamp"]),
            default="error",
            show_default=True,
            help="NaN/Inf/negative texels.",
        ),
    ],
)
#: The object, material and camera options ``render`` and ``view`` share.
_SCENE_OPTIONS = [
    click.option("--object", "obj", default="sphere", show_default=True, help="Built-in or file."),
    click.option("--material", default="mirror", show_default=True, help="mirror, glossy:R, ..."),
    click.option("--fresnel", type=click.Choice(["none", "schlick", "exact"]), help="Mirror only."),
    click.option("--ior", type=float, help="Index of refraction (Fresnel, F0)."),
    click.option("--tint", help="Colour: #rrggbb or r,g,b (linear)."),
    click.option("--normal-map", help="bumps[:FREQ[:SLOPE]] or a tangent-space image."),
    click.option("--normals", type=click.Choice(["smooth", "flat"]), default="smooth"),
    click.option("--detail", type=int, help="Teapot tessellation level (default 10)."),
    click.option("--shading", type=click.Choice(["pixel", "vertex"]), default="pixel"),
    click.option("--eye", default="0,0,4", show_default=True),
    click.option("--target", default="0,0,0", show_default=True),
    click.option("--up", default="0,1,0", show_default=True),
    click.option("--fov", type=float, default=40.0, show_default=True, help="Vertical, degrees."),
]


def scene_options(f):
    """Add :data:`_SCENE_OPTIONS` to a command, in their order."""
    for option in reversed(_SCENE_OPTIONS):
        f = option(f)
    return f


_common_out = _bundle(
    Writing,
    "writing",
    [
        click.option("--layout", type=_LAYOUT, help="Output cube layout (default hcross)."),
        click.option("--out-convention", type=_CONV, help="Write in another tool's convention."),
        click.option(
            "--exposure",
            type=float,
            default=0.0,
            show_default=True,
            help="Stops, for PNG/JPEG output.",
        ),
        click.option(
            "--tonemap",
            type=click.Choice(sorted(TONEMAPS)),
            default="aces",
            show_default=True,
            help="Tone map for PNG/JPEG output.",
        ),
        click.option(
            "--dtype",
            type=click.Choice(["half", "float"]),
            help="EXR sample type (default half; sky and lut write float).",
        ),
        click.option("--max-memory", help="Refuse outputs needing more memory (e.g. 8G)."),
    ],
)


def _check_output_size(proj, size, channels, max_memory, src=None):
    """Refuse an output of ``proj`` at ``size`` that would not fit: the pixels
    (three copies on the way to the file) and, when converted from ``src``
    (an EnvMap), building the conversion's plan, cached or not."""
    from .budget import convert_bytes
    from .io.images import check_memory
    from .sparse import KMAX, apply_bytes, lookup

    shape = proj.shape(size)
    # A plan numpy applies from the cache is not built: its product is counted
    # (and numba, which the build's estimate imports, is not imported).
    plan = None
    if src is not None:
        hit = lookup(src.projection, src.shape, proj, shape, src.plan_matrix(), KMAX)
        if hit is not None:
            ent = hit[1]["ent"][0]
            plan = apply_bytes(ent, math.prod(shape), math.prod(src.shape), channels)
    need = convert_bytes(None if src is None else src.shape, shape, channels, plan)
    check_memory(
        need,
        parse_bytes(max_memory),
        what=f"a {proj.name} map of size {size}" + ("" if src is None else " and its plan"),
        hint="choose a smaller --size",
    )


@cli.command()
@click.argument("inp", metavar="IN", type=click.Path(dir_okay=False))
@click.argument("out", metavar="OUT", type=click.Path(dir_okay=False))
@click.option("--to", "dst", type=_PROJ, required=True, help="Output projection.")
@click.option("--size", help="Lat-long width (2k = 2048x1024), cube face edge, or side.")
@click.option(
    "--rotate",
    help="yaw,pitch,roll in degrees: R = Ry(yaw) Rx(pitch) Rz(roll); missing trailing ones are 0.",
)
@click.option("--basis", help="Sphere/angular output basis: forward,up (e.g. -z,+y).")
@click.option(
    "--format",
    "tex_format",
    type=click.Choice(sorted(PIXEL_FORMATS)),
    help="Pixel format of a .ktx2/.ktx/.dds output (default rgba16f).",
)
@click.option(
    "--mips",
    type=click.Choice(["box", "ggx"]),
    help="Mip chain of a .ktx2/.ktx/.dds output: box (2x2 averages to 1x1) or ggx "
    "(prefiltered, roughness 0 to 1, down to 8x8 faces; cube only).",
)
@_common_in
@_common_out
def convert(inp, out, dst, size, rotate, basis, tex_format, mips, reading, writing):
    """Convert IN to another projection, size, layout, convention or GPU container.

    OUT's suffix picks the file type: .exr (half floats unless --dtype float),
    .hdr, .pfm, .tif, .png/.jpg (tone-mapped), or a GPU texture: .ktx2, .ktx
    or .dds (a cube with --to cube, else a 2D texture).
    """
    from .io.maps import LDR_SUFFIXES

    writing.check(dst)
    hdr_out = Path(out).suffix.lower() not in LDR_SUFFIXES
    env = reading.load(inp, max_memory=writing.max_memory, lighting=hdr_out)
    if rotate:
        env = env.transform(parse_rotation(rotate))
    proj = _out_projection(dst, parse_basis(basis))
    n = env.default_size(proj) if size is None else parse_size(size)
    _check_output_size(proj, n, env.channels, writing.max_memory, env)
    if mips == "ggx" and proj.name != "cube":
        raise LightprobeError(f"--mips ggx is for cube outputs (--to cube), not {proj.name}")
    chain = mips
    with step(f"resampling to {proj.name} {n}"):
        t = time.perf_counter()
        if mips == "ggx":
            from .lighting.prefilter import prefilter

            levels, _ = prefilter(env, size=n)
            res, chain = levels[0], levels[1:]
        else:
            res = env.to(proj, n)
        took = time.perf_counter() - t
    files = writing.save(res, out, format=tex_format, mips=chain)
    say(f"wrote {', '.join(map(str, files))} ({res!r}, resampled in {took * 1e3:.0f} ms)")


@cli.command()
@click.argument("inp", metavar="IN", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
@_common_in
def info(inp, as_json, reading):
    """Statistics of an environment map."""
    from .io.images import read_image
    from .io.texture import container_of, read_texture
    from .stats import describe

    tex = read_texture(inp) if container_of(inp) and Path(inp).exists() else None
    env = None
    if tex is not None:
        raw = tex.levels[0]
    elif reading.nonfinite == "error":  # the usual file has no bad texel: read it once
        try:
            env = reading.load(inp)
            raw = env.faces
        except LightprobeError:  # bad texels (or a bad file, which the read below names)
            env = None
    if env is None:
        if tex is None:
            raw = read_image(inp).pixels if Path(inp).exists() else None
        env = reading.load(inp, "zero" if reading.nonfinite == "error" else None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LightprobeWarning)
        report = describe(env, raw)
    report = {"file": str(inp), **report}
    if tex is not None:  # what the container holds beyond level 0
        report |= {
            "container": container_of(inp),
            "format": tex.format,
            "mip_levels": len(tex.levels),
            "mip_sizes": [f"{lv.shape[2]}x{lv.shape[1]}" for lv in tex.levels],
            "metadata_keys": sorted(tex.metadata),
        }
    if as_json:  # JSON has no Inf or NaN (a sum of texels near the float32 limit): null
        click.echo(json.dumps(_finite_or_null(report), indent=2, allow_nan=False))
        return
    for key, value in report.items():
        click.echo(f"{key:>20}: {value}")


def _finite_or_null(value):
    """``value`` with every non-finite float, at any depth, replaced by None."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite_or_null(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_or_null(v) for v in value]
    return value


def _sky_options(f):
    f = click.option(
        "--sun-elevation",
        type=float,
        default=SUN_ELEVATION,
        show_default=True,
        help="Degrees above the horizon.",
    )(f)
    f = click.option(
        "--sun-azimuth",
        type=float,
        default=SUN_AZIMUTH,
        show_default=True,
        help="Compass degrees: 0 toward -Z, 90 toward +X.",
    )(f)
    f = click.option(
        "--turbidity",
        type=float,
        default=TURBIDITY,
        show_default=True,
        help="Haze, 1.7 (very clear) to 10.",
    )(f)
    return f


@cli.command("sky")
@click.argument("out", type=click.Path(dir_okay=False))
@click.option("--size", default="1k", show_default=True, help="Lat-long width or face edge.")
@click.option("--to", "dst", type=_PROJ, default="latlong", show_default=True)
@_sky_options
@_common_out
def sky_cmd(out, size, dst, sun_elevation, sun_azimuth, turbidity, writing):
    """Generate a clear sky (Preetham et al. 1999) with a physically bright sun."""
    writing.check(dst)
    from .generate import sky

    n = parse_size(size)
    _check_output_size(get_projection(dst), n, 3, writing.max_memory)
    with step("generating the sky"):
        env = sky(
            n,
            projection=dst,
            sun_elevation=sun_elevation,
            sun_azimuth=sun_azimuth,
            turbidity=turbidity,
        )
    files = writing.save(env, out, "float")
    say(f"wrote {', '.join(map(str, files))}")


@cli.command("pattern")
@click.argument("out", type=click.Path(dir_okay=False))
@click.option("--size", default="1k", show_default=True, help="Lat-long width or face edge.")
@click.option("--to", "dst", type=_PROJ, default="latlong", show_default=True)
@_common_out
def pattern_cmd(out, size, dst, writing):
    """Generate the orientation test pattern (labelled faces, 15° grid)."""
    writing.check(dst)
    from .generate import pattern

    n = parse_size(size)
    proj = get_projection(dst)
    _check_output_size(proj, n, 3, writing.max_memory)
    face = n if proj.name == "cube" else max(n // 4, 8)
    with step("drawing the pattern"):
        env = pattern(face)
        env = env if proj.name == "cube" else env.to(proj, n)
    files = writing.save(env, out)
    say(f"wrote {', '.join(map(str, files))}")


@cli.command("sh")
@click.argument("inp", metavar="IN", type=click.Path(dir_okay=False))
@click.option("--bands", type=int, default=3, show_default=True, help="SH bands (9 coeffs = 3).")
@click.option(
    "--window",
    type=click.Choice(["none", "hann", "lanczos", "auto"]),
    default="auto",
    show_default=True,
    help="Window against ringing.",
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["json", "txt", "glsl", "hlsl", "wgsl"]),
    default="json",
    show_default=True,
)
@click.option(
    "--units",
    type=click.Choice(["E", "E/pi"]),
    default="E/pi",
    show_default=True,
    help="What the irradiance coefficients return.",
)
@click.option(
    "--out-convention",
    type=_CONV,
    help="Coefficients over this tool's world axes (as bake gives its engine).",
)
@click.option("-o", "--output", type=click.Path(dir_okay=False), help="File (default stdout).")
@_common_in
def sh_cmd(inp, bands, window, fmt, units, out_convention, output, reading):
    """Spherical-harmonic coefficients of IN, for diffuse lighting in shaders."""
    from .api import sh
    from .io.images import write_text

    env = reading.load(inp, lighting=True)
    with step("projecting onto spherical harmonics"):
        res = sh(env, bands=bands, window=window, units=units,
                 convention=out_convention or "lightprobe")  # fmt: skip
    text = res.export(fmt)
    if output:
        write_text(output, text)
        say(f"wrote {output}")
    else:
        click.echo(text, nl=False)


@cli.command("irradiance")
@click.argument("inp", metavar="IN", type=click.Path(dir_okay=False))
@click.argument("out", metavar="OUT", type=click.Path(dir_okay=False))
@click.option(
    "--method",
    type=click.Choice(["sh", "exact"]),
    default="sh",
    show_default=True,
    help="Spherical harmonics, or the brute-force cosine integral (the reference).",
)
@click.option("--bands", type=int, default=3, show_default=True)
@click.option(
    "--window",
    type=click.Choice(["none", "hann", "lanczos", "auto"]),
    default="auto",
    show_default=True,
    help="SH window (sh method): auto keeps E non-negative; none rings below 0 beside a sun.",
)
@click.option("--to", "dst", type=_PROJ, default="cube", show_default=True)
@click.option("--size", default="32", show_default=True)
@click.option("--units", type=click.Choice(["E", "E/pi"]), default="E", show_default=True)
@_common_in
@_common_out
def irradiance_cmd(inp, out, method, bands, window, dst, size, units, reading, writing):
    """Irradiance map of IN: the light a diffuse surface of each normal receives."""
    writing.check(dst)
    from .lighting.irradiance import irradiance

    env = reading.load(inp, max_memory=writing.max_memory, lighting=True)
    n = parse_size(size)
    _check_output_size(get_projection(dst), n, env.channels, writing.max_memory)
    with step(f"irradiance ({method})"):
        res = irradiance(
            env, method=method, bands=bands, window=window, projection=dst, size=n, units=units
        )
    files = writing.save(res, out)
    say(f"wrote {', '.join(map(str, files))} ({units})")


@cli.command("prefilter")
@click.argument("inp", metavar="IN", type=click.Path(dir_okay=False))
@click.argument("outdir", metavar="OUTDIR", type=click.Path(file_okay=False))
@click.option(
    "--lobe",
    type=click.Choice(["ggx", "charlie", "phong", "phongbrdf", "blinn", "blinnbrdf"]),
    default="ggx",
    show_default=True,
)
@click.option("--size", type=int, default=256, show_default=True, help="Face edge of level 0.")
@click.option("--levels", type=int, help="Mip levels (default: down to 8² faces).")
@click.option(
    "--schedule",
    type=click.Choice(["linear", "filament"]),
    default="linear",
    show_default=True,
    help="Roughness per level.",
)
@click.option("--roughness", help="Explicit roughness per level, comma-separated.")
@click.option(
    "--method",
    type=click.Choice(["direct", "fis", "exact"]),
    default="direct",
    show_default=True,
    help="direct: deterministic lobe sum (default); fis: filtered importance sampling; "
    "exact: brute force.",
)
@click.option("--samples", type=int, default=256, show_default=True, help="FIS samples per texel.")
@click.option("--gloss-scale", type=float, default=10, show_default=True, help="cmft lobes.")
@click.option("--gloss-bias", type=float, default=1, show_default=True, help="cmft lobes.")
@click.option(
    "--to",
    "dst",
    type=_PROJ,
    default="cube",
    show_default=True,
    help="Projection of the levels (each as many texels as its cube level).",
)
@_common_in
@_common_out
def prefilter_cmd(
    inp,
    outdir,
    lobe,
    size,
    levels,
    schedule,
    roughness,
    method,
    samples,
    gloss_scale,
    gloss_bias,
    dst,
    reading,
    writing,
):
    """Glossy prefiltered mip chain of IN: one EXR per level and manifest.json."""
    writing.check(dst)
    from .budget import prefilter_bytes
    from .io.images import check_memory, replace_folder
    from .lighting.prefilter import prefilter

    env = reading.load(inp, max_memory=writing.max_memory, lighting=True)
    check_memory(
        prefilter_bytes(env.shape, size, env.channels),
        parse_bytes(writing.max_memory),
        what=f"prefiltering to {size}-texel faces",
        hint="choose a smaller --size",
    )
    rough = None
    if roughness:
        try:
            rough = [float(r) for r in roughness.split(",")]
        except ValueError:
            raise LightprobeError(f"--roughness expects numbers, got {roughness!r}") from None
        levels = levels or len(rough)
    with step(f"prefiltering ({lobe}, {method})"):
        maps, info = prefilter(
            env,
            lobe=lobe,
            size=size,
            levels=levels,
            schedule=schedule,
            roughness=rough,
            method=method,
            samples=samples,
            gloss_scale=gloss_scale,
            gloss_bias=gloss_bias,
            projection=dst,
        )
    layout = cube_layout(writing.layout, writing.out_convention) if dst == "cube" else None
    with replace_folder(outdir) as out:  # the levels and manifest.json replace the old set
        _write_levels(out, maps, info, inp, dst, layout, lobe, method, samples, writing)
    say(f"wrote {len(maps)} levels and manifest.json to {outdir}")


def _write_levels(out, maps, info, inp, dst, layout, lobe, method, samples, writing) -> None:
    """The files of ``prefilter`` into the new folder ``out``."""
    from .io.images import write_text

    for m, i in zip(maps, info, strict=True):
        i["file"] = f"level_{i['level']:02d}.exr"
        i["shape"] = list(m.pixels.shape)
        files = writing.save(m, out / i["file"], "half")
        if len(files) > 1:  # --layout faces: six files a level
            i["files"] = [Path(f).name for f in files]
    manifest = {
        "source": str(inp),
        "projection": dst,
        "layout": layout,
        "convention": writing.out_convention or "lightprobe",
        "lobe": lobe,
        "method": method,
        "samples": samples if method == "fis" else None,
        "units": "radiance (as the source)",
        "levels": info,
    }
    write_text(out / "manifest.json", json.dumps(manifest, indent=2))


@cli.command("lut")
@click.argument("out", type=click.Path(dir_okay=False))
@click.option("--size", type=int, default=128, show_default=True, help="Texels per side.")
@click.option("--samples", type=int, default=4096, show_default=True, help="GGX samples per texel.")
@click.option("--multiscatter", is_flag=True, help="Store (B, A + B) for energy compensation.")
@click.option("--separable", is_flag=True, help="Separable Smith masking (default correlated).")
def lut_cmd(out, size, samples, multiscatter, separable):
    """The split-sum BRDF table (scale, bias of F0) over n·v (columns) and roughness (rows).

    .exr stores it in R and G (B = 0); .f32 / .f16 write raw little-endian
    row-major (size, size, 2) for engines.
    """
    from .budget import lut_bytes
    from .io.images import atomic_write, check_memory, write_image
    from .lighting.brdf_lut import dfg_lut

    check_memory(
        lut_bytes(size), what=f"a {size}x{size} BRDF table", hint="choose a smaller --size"
    )
    with step("integrating the BRDF table"):
        table = dfg_lut(size, samples=samples, multiscatter=multiscatter, correlated=not separable)
    ext = Path(out).suffix.lower()
    if ext in (".f32", ".f16"):
        raw = table.astype("<f4" if ext == ".f32" else "<f2").tobytes()
        atomic_write(out, lambda tmp: Path(tmp).write_bytes(raw))
    else:
        rgb = np.concatenate([table, np.zeros_like(table[..., :1])], axis=-1)
        write_image(out, rgb, dtype="float")
    say(f"wrote {out} ({size}x{size}, {'multiscatter' if multiscatter else 'A, B'})")


@cli.command("bake")
@click.argument("inp", metavar="ENV")
@click.argument("outdir", type=click.Path(file_okay=False))
@click.option(
    "--preset",
    type=click.Choice(["gltf", "filament", "threejs", "unity", "unreal", "godot", "raw"]),
    default="gltf",
    show_default=True,
    help="Engine: container, format and convention.",
)
@click.option("--size", default="256", show_default=True, help="Face edge of specular level 0.")
@click.option("--levels", type=int, help="Specular levels (default: down to 8x8; Filament 1x1).")
@click.option("--skybox-size", help="Face edge of the skybox cube (default: source's, <= 1024).")
@click.option("--name", default="env", show_default=True, help="Base name of the files.")
@click.option("--samples", type=int, default=256, show_default=True, help="FIS samples per texel.")
@click.option("--max-memory", help="Refuse a bake needing more memory (e.g. 8G).")
@_common_in
def bake_cmd(inp, outdir, preset, size, levels, skybox_size, name, samples, max_memory, reading):
    """Everything an engine needs to light with ENV (a map, or 'sky' for the built-in one)."""
    from .bake import bake, check_name
    from .generate import sky

    check_name(name)
    env = (
        sky(size=2048) if inp == "sky" else reading.load(inp, max_memory=max_memory, lighting=True)
    )
    with step(f"baking for {preset}"):
        manifest = bake(
            env,
            outdir,
            preset,
            size=parse_size(size),
            levels=levels,
            skybox_size=parse_size(skybox_size),
            name=name,
            source=None if inp == "sky" else inp,
            samples=samples,
            max_memory=parse_bytes(max_memory),
        )
    say(f"wrote {len(manifest['files'])} files and manifest.json to {outdir}")


@cli.command("view")
@click.argument("inp", metavar="ENV|BAKEDIR")
@click.option("--port", type=int, default=0, show_default=True, help="Port on 127.0.0.1 (0: free).")
@click.option("--no-browser", is_flag=True, help="Print the URL only; open no browser.")
@scene_options
@click.option("--exposure", default="auto", show_default=True, help="Stops, or auto (as render's).")
@click.option(
    "--tonemap", type=click.Choice(["aces", "reinhard", "none"]), default="aces", show_default=True
)
@click.option("--blur", type=float, default=0.0, show_default=True, help="Skybox mip level.")
@click.option(
    "--preset",
    type=click.Choice(["view", "gltf", "threejs", "godot"]),
    default="view",
    show_default=True,
    help="The bake: the viewer's own (float, render's chain) or what an engine gets.",
)
@click.option("--size", default="256", show_default=True, help="Face edge of the bake's chain.")
@click.option("--samples", type=int, default=64, show_default=True, help="Bake samples per texel.")
@_common_in
def view_cmd(inp, port, no_browser, obj, material, fresnel, ior, tint, normal_map, normals, detail,
             shading, eye, target, up, fov, exposure, tonemap, blur, preset, size, samples,
             reading):  # fmt: skip
    """Show ENV (a map, 'sky', or a bake folder) live in a browser, as lightprobe render would."""
    from .cli_render import _vec
    from .render.camera import Camera
    from .render.materials import parse_material
    from .render.mesh import get_mesh
    from .render.normalmap import get_normal_map
    from .viewer import make_view, prepare, serve_until_interrupted
    from .viewer.payload import ViewSettings

    if exposure.strip().lower() != "auto":
        try:
            exposure = float(exposure)
        except ValueError:
            raise LightprobeError(f"--exposure expects stops or auto, got {exposure!r}") from None
    settings = ViewSettings(
        Camera(_vec("eye", eye), _vec("target", target), _vec("up", up), fov),
        parse_material(material, fresnel=fresnel, ior=ior, tint=tint),
        "auto" if isinstance(exposure, str) else exposure,
        tonemap,
        blur,
        shading,
        get_normal_map(normal_map),
    )
    mesh = get_mesh(obj, normals, detail)
    with step(f"preparing {inp}"):
        folder = prepare(
            inp,
            load=functools.partial(reading.load, lighting=True),
            size=parse_size(size),
            samples=samples,
            preset=preset,
            log=say,
        )
    server = make_view(folder, mesh, settings, port=port)
    serve_until_interrupted(server, browser=not no_browser, say=say)


@cli.command()
@click.option(
    "--out",
    "out_dir",
    default="lightprobe-demo",
    show_default=True,
    type=click.Path(file_okay=False),
    help="Directory for the results.",
)
@click.option("--size", default="1k", show_default=True, help="Lat-long width of the sky.")
def demo(out_dir, size):
    """Run the main job on the built-in sky: every projection, layout, and a contact sheet."""
    from .demo import run_demo

    for line in run_demo(Path(out_dir), parse_size(size)):
        say(line)


from .cli_batch import batch  # noqa: E402
from .cli_lights import lights, sampling_table  # noqa: E402  (so do these)
from .cli_render import render  # noqa: E402  (it reuses the option bundles above)
from .cli_uniformity import uniformity  # noqa: E402

cli.add_command(render)
cli.add_command(uniformity)
cli.add_command(lights)
cli.add_command(sampling_table)
cli.add_command(batch)


#: What a command's first run compiles, in seconds on two cores (bench/coldstart.py's
#: compile CPU-s, rounded up): said once when it starts, so a wait is not a hang.
_COMPILE_SECONDS = {"convert": 20, "prefilter": 25, "demo": 40}


def _first_compile_notice(argv) -> None:
    """Register the one line a command's first run says when it compiles kernels."""
    args = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in args if not a.startswith("-")), "")
    seconds = _COMPILE_SECONDS.get(command, 30)
    notices.on_first_compile(lambda: say(f"compiling kernels (first run only, about {seconds} s)"))


def main(argv=None) -> int:
    """Entry point: run the CLI, turning user errors into one line and status 1."""
    _first_compile_notice(argv)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", LightprobeWarning)
            warnings.showwarning = _show_warning
            cli.main(args=argv, prog_name="lightprobe", standalone_mode=False)
        return 0
    except LightprobeError as e:
        say(f"lightprobe: error: {_flags(e)}", fg="red", bold=True)
        return 1
    except click.exceptions.Abort:
        say("aborted")
        return 130
    except click.ClickException as e:
        e.show()
        return e.exit_code
    except click.exceptions.Exit as e:
        return e.exit_code


def _flags(e: LightprobeError) -> str:
    """The error's text, the library parameters it names said as options
    (``skybox_size`` -> ``--skybox-size``)."""
    text = str(e)
    params = (e.param,) if isinstance(e.param, str) else (e.param or ())
    flags = getattr(e, "flags", {})
    for param in params:
        flag = flags.get(param) or "--" + param.replace("_", "-")
        text = re.sub(rf"(?<![\w-]){re.escape(param)}(?![\w-])", flag, text)
    return text


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """A warning as one line; the library's ``dtype='float'`` said as the option."""
    text = str(message).replace("dtype='float'", "--dtype float")
    say(f"lightprobe: warning: {text}", fg="yellow")


def run() -> None:
    """Console-script entry point.

    numba checks for BLAS (by importing ``scipy.linalg``, ~0.15 s) the first
    time it loads any kernel; lightprobe's kernels use no BLAS, so the command
    tells numba there is none.  Likewise, numba's typing registries import
    cffi and build a ``cffi.FFI()`` on that first load, to type cffi
    functions (~0.02-0.05 s); lightprobe calls none, and nothing the
    command runs needs cffi.  Only this process, never a library user's.

    Once a command has returned, its files are written, closed and renamed
    into place, so the process flushes its output and leaves without the
    interpreter's teardown: freeing the objects of numba, LLVM and
    OpenImageIO took ~0.15 s, a sixth of a whole conversion.  A command that
    raises still unwinds normally.
    """
    import signal

    from .entry import interrupted

    signal.signal(signal.SIGINT, interrupted)  # already, when started by lightprobe.entry
    sys.modules.setdefault("scipy.linalg.cython_blas", None)
    sys.modules.setdefault("cffi", None)
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    run()
