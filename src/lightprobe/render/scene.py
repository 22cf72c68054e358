"""Scene files: several objects, their materials and transforms, camera, environment.

A scene is a JSON (``.json``) or TOML (``.toml``) file; paths in it are
relative to the file.  Every key is optional except ``objects``::

    output = "scene.png"                 # used when the command line gives no OUT

    [environment]
    map = "sky"                          # "sky" (built-in) or a map file
    rotate = [0, 0, 0]                   # yaw, pitch, roll in degrees
    sun_elevation = 35                   # sky only (defaults: 35, 150, turbidity 3)
    sun_azimuth = 150

    [camera]
    eye = [0, 0, 4]
    target = [0, 0, 0]
    up = [0, 1, 0]
    fov = 40                             # vertical, degrees

    [render]
    size = "512x512"                     # or [512, 512]
    spp = 4                              # square: 1, 4, 9, 16...
    shading = "pixel"                    # or "vertex"
    background = "env"                   # or a colour: "#202020", [0.1, 0.1, 0.1]
    exposure = 0
    bounces = 1                          # dynamic cube-map passes
    dynamic_size = 128

    [[objects]]
    mesh = "sphere"                      # built-in name or a mesh file
    material = "mirror"                  # as --material, e.g. "glossy:0.2", "pbr:..."
    fresnel = "schlick"                  # mirror: none | schlick | exact
    ior = 1.5
    tint = [1, 0.8, 0.6]
    translate = [0, 0, 0]
    rotate = [0, 0, 0]                   # yaw, pitch, roll (degrees)
    scale = 1                            # or [sx, sy, sz]
    normals = "smooth"                   # or "flat"
    normal_map = "bumps"                 # "bumps[:FREQ[:SLOPE]]" or an image file
    uv_repeat = 1
    detail = 10                          # teapot tessellation level
    dynamic = false                      # reflect the other objects (dynamic cube map)
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from ..errors import LightprobeError
from ..frames import rotation_matrix
from .camera import Camera
from .materials import parse_color, parse_material
from .mesh import BUILTINS, get_mesh
from .normalmap import get_normal_map
from .raster import transform_matrix
from .renderer import Instance

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    tomllib = None
_TOML_ERROR = tomllib.TOMLDecodeError if tomllib else ValueError

_TOP = {"output", "environment", "camera", "render", "objects"}
_OBJECT = {
    "mesh",
    "material",
    "fresnel",
    "ior",
    "tint",
    "eta",
    "k",
    "translate",
    "rotate",
    "scale",
    "normals",
    "normal_map",
    "uv_repeat",
    "detail",
    "dynamic",
}
_RENDER = {"size", "spp", "shading", "background", "exposure", "bounces", "dynamic_size"}
_CAMERA = {"eye", "target", "up", "fov"}
_ENV = {"map", "rotate", "sun_elevation", "sun_azimuth", "turbidity"}


@dataclass(frozen=True)
class SceneFile:
    """A parsed scene file: objects, camera, environment spec and render options."""

    objects: list[Instance]
    camera: Camera
    environment: dict
    render: dict
    output: str | None


def _check_keys(where: str, table: dict, known: set) -> None:
    if not isinstance(table, dict):
        raise LightprobeError(f"{where} must be a table, got {type(table).__name__}")
    extra = sorted(set(table) - known)
    if extra:
        raise LightprobeError(
            f"{where}: unknown key {extra[0]!r}; known: {', '.join(sorted(known))}"
        )


def parse_size(value) -> tuple[int, int]:
    """``"WxH"``, ``"N"`` (square) or ``[W, H]`` to ``(W, H)``."""
    try:
        if isinstance(value, (list, tuple)):
            w, h = (int(v) for v in value)
        else:
            parts = str(value).lower().split("x")
            w = int(parts[0])
            h = int(parts[1]) if len(parts) == 2 else w
            if len(parts) > 2:
                raise ValueError
    except (ValueError, TypeError):
        raise LightprobeError(f"size must be WxH (e.g. 800x600), got {value!r}") from None
    if not (1 <= w <= 16384 and 1 <= h <= 16384):
        raise LightprobeError(f"image size must be 1..16384 pixels a side, got {w}x{h}")
    return w, h


def load_scene(path: str | Path) -> SceneFile:
    """Read and check a scene file (see the module docstring for the format)."""
    p = Path(path)
    if not p.is_file():
        raise LightprobeError(f"{p}: no such scene file")
    try:
        text = p.read_text(encoding="utf-8")
        if p.suffix.lower() == ".toml":
            if tomllib is None:  # pragma: no cover - Python 3.10
                raise LightprobeError(f"{p}: TOML scenes need Python 3.11; use JSON")
            data = tomllib.loads(text)
        elif p.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            raise LightprobeError(f"{p}: a scene file must be .json or .toml, got {p.suffix!r}")
    except (_TOML_ERROR, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise LightprobeError(f"{p}: cannot parse the scene ({e})") from None
    try:
        return _scene(data, p.parent)
    except LightprobeError as e:
        raise LightprobeError(f"{p}: {e}") from None


def _scene(data: dict, base: Path) -> SceneFile:
    _check_keys("the scene", data, _TOP)
    objs = data.get("objects")
    if not isinstance(objs, list) or not objs:
        raise LightprobeError("the scene needs a non-empty list of objects")
    cam = data.get("camera", {})
    _check_keys("camera", cam, _CAMERA)
    camera = Camera(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in cam.items()})
    env = dict(data.get("environment", {}))
    _check_keys("environment", env, _ENV)
    if "map" in env and env["map"] != "sky":
        env["map"] = str(base / env["map"])
    opts = dict(data.get("render", {}))
    _check_keys("render", opts, _RENDER)
    if "size" in opts:
        opts["size"] = parse_size(opts["size"])
    bg = opts.get("background", "env")
    opts["background"] = None if bg == "env" else parse_color(bg, "background")
    out = data.get("output")
    out = None if out is None else str(base / out)
    return SceneFile([_object(i, o, base) for i, o in enumerate(objs)], camera, env, opts, out)


def _object(i: int, o: dict, base: Path) -> Instance:
    where = f"object {i}"
    _check_keys(where, o, _OBJECT)
    try:
        spec = str(o.get("mesh", "sphere"))
        spec = spec if spec in BUILTINS else str(base / spec)
        mesh = get_mesh(spec, o.get("normals", "smooth"), o.get("detail"))
        material = parse_material(
            o.get("material", "mirror"),
            fresnel=o.get("fresnel"),
            ior=o.get("ior"),
            tint=o.get("tint"),
            eta=o.get("eta"),
            k=o.get("k"),
        )
        rot = o.get("rotate", [0, 0, 0])
        if not isinstance(rot, list) or len(rot) != 3:
            raise LightprobeError(f"rotate must be [yaw, pitch, roll], got {rot!r}")
        matrix = transform_matrix(
            o.get("translate", [0, 0, 0]), rotation_matrix(*rot), o.get("scale", 1.0)
        )
        nm = o.get("normal_map")
        if nm and nm != "bumps" and not str(nm).startswith("bumps:"):
            nm = str(base / nm)
        normal_map = get_normal_map(nm, float(o.get("uv_repeat", 1.0)))
    except LightprobeError as e:
        raise LightprobeError(f"{where}: {e}") from None
    except (TypeError, ValueError) as e:
        raise LightprobeError(f"{where}: {e}") from None
    return Instance(mesh, material, matrix, normal_map, bool(o.get("dynamic", False)))
