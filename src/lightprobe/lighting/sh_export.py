"""SH coefficients as files: JSON, plain text, and GLSL / HLSL / WGSL snippets.

The shader snippets carry the irradiance coefficients multiplied by the
basis constants and the cosine-lobe factors, so evaluating irradiance is
nine multiply-adds on the normal's polynomials::

    E(n) = C0 + C1 y + C2 z + C3 x + C4 xy + C5 yz + C6 (3z² − 1) + C7 xz + C8 (x² − y²)

with ``n = (x, y, z)`` a unit normal in lightprobe's frame (+Y up, −Z
forward).  Each snippet's header says whether it returns ``E`` or ``E/π``.
"""

from __future__ import annotations

import json

import numpy as np

from ..errors import LightprobeError
from . import sh

FORMATS = ("json", "txt", "glsl", "hlsl", "wgsl")

# The polynomial each of the first nine basis functions is a multiple of.
_POLY = ("1", "y", "z", "x", "x*y", "y*z", "(3.0*z*z - 1.0)", "x*z", "(x*x - y*y)")


def basis_constants() -> np.ndarray:
    """``K_k`` with ``Y_k(n) = K_k · poly_k(n)`` for the first nine functions."""
    return sh._poly_constants()


_OUR_FRAME = "lightprobe frame (+Y up, -Z forward)"


def export(
    coeffs: np.ndarray,
    fmt: str,
    *,
    window: np.ndarray | None = None,
    units: str = "E/pi",
    frame: str = _OUR_FRAME,
) -> str:
    """Text of the SH file in format ``fmt``.

    Parameters
    ----------
    coeffs : (n², C) ndarray
        Radiance coefficients (:func:`lightprobe.lighting.sh.project`).
    fmt : {'json', 'txt', 'glsl', 'hlsl', 'wgsl'}
    window : (n,) ndarray, optional
        Per-band window applied to the irradiance.
    units : {'E', 'E/pi'}
        What the irradiance coefficients and shader functions return.
    frame : str
        The frame the coefficients are in, as the files should state it.

    Examples
    --------
    >>> import numpy as np
    >>> c = np.zeros((9, 3)); c[0] = 2 * np.sqrt(np.pi)  # radiance 1 everywhere
    >>> "return" in export(c, "glsl")
    True
    """
    if fmt not in FORMATS:
        raise LightprobeError(f"unknown SH format {fmt!r}; known: {', '.join(FORMATS)}")
    if units not in ("E", "E/pi"):
        raise LightprobeError(f"units must be E or E/pi, got {units!r}")
    coeffs = np.asarray(coeffs, np.float64)
    bands = int(round(np.sqrt(coeffs.shape[0])))
    irr = sh.irradiance_coefficients(coeffs, window)
    if units == "E/pi":
        irr = irr / np.pi
    if fmt == "json":
        return json.dumps(
            {
                "bands": bands,
                "basis": "real orthonormal SH, no Condon-Shortley phase, polar axis z, "
                f"{frame}; index l*l + l + m",
                "radiance": coeffs.tolist(),
                "irradiance": irr.tolist(),
                "irradiance_units": units,
                "window": None if window is None else [float(w) for w in window],
            },
            indent=2,
        )
    if fmt == "txt":
        rows = [f"# bands {bands}; radiance coefficients, index l*l + l + m"]
        rows += [" ".join(f"{v:.9g}" for v in c) for c in coeffs]
        return "\n".join(rows) + "\n"
    return _shader(fmt, premultiplied(coeffs, window, units), units, frame)


def premultiplied(
    coeffs: np.ndarray, window: np.ndarray | None = None, units: str = "E/pi"
) -> np.ndarray:
    """``(9, C)`` constants ``C_k`` with ``E(n) = Σ C_k poly_k(n)`` (or ``E/π``):
    the irradiance coefficients times the basis constants, what the shader
    snippets and Filament's ``sh`` entry hold."""
    coeffs = np.asarray(coeffs, np.float64)
    bands = int(round(np.sqrt(coeffs.shape[0])))
    if bands > 3:
        raise LightprobeError(f"shader formats take at most 3 bands (9 coefficients), got {bands}")
    irr = sh.irradiance_coefficients(coeffs, window) / (np.pi if units == "E/pi" else 1.0)
    pre = np.zeros((9, coeffs.shape[1]))
    pre[: bands * bands] = irr * basis_constants()[: bands * bands, None]
    return pre


def _vec(values, ctor):
    v = list(values) + [values[-1]] * (3 - len(values)) if len(values) < 3 else list(values[:3])
    return f"{ctor}({', '.join(f'{x:.9g}' for x in v)})"


def _header(units: str, comment: str, frame: str) -> str:
    what = (
        "irradiance / pi (multiply by albedo for diffuse radiance)"
        if units == "E/pi"
        else ("irradiance E")
    )
    return f"{comment} lightprobe SH: returns {what}; n is a unit normal in the {frame}.\n"


#: Per shading language: vector type, constant-array opening and closing, and
#: the function's opening lines.
_LANGUAGES = {
    "glsl": (
        "vec3",
        "const vec3 SH_C[9] = vec3[9](",
        ");",
        "vec3 shIrradiance(vec3 n) {\n    float x = n.x, y = n.y, z = n.z;",
    ),
    "hlsl": (
        "float3",
        "static const float3 SH_C[9] = {",
        "};",
        "float3 ShIrradiance(float3 n) {\n    float x = n.x, y = n.y, z = n.z;",
    ),
    "wgsl": (
        "vec3<f32>",
        "const SH_C = array<vec3<f32>, 9>(",
        ");",
        "fn sh_irradiance(n: vec3<f32>) -> vec3<f32> {\n"
        "    let x = n.x;\n    let y = n.y;\n    let z = n.z;",
    ),
}


def _shader(fmt: str, pre: np.ndarray, units: str, frame: str) -> str:
    vec, opening, closing, function = _LANGUAGES[fmt]
    items = ",\n    ".join(_vec(c, vec) for c in pre)
    terms = [f"SH_C[{k}]" + ("" if k == 0 else f" * {_POLY[k]}") for k in range(9)]
    body = "    return " + "\n        + ".join(terms) + ";\n"
    head = _header(units, "//", frame)
    return head + f"{opening}\n    {items}{closing}\n{function}\n" + body + "}\n"
