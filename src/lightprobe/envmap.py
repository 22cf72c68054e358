"""``EnvMap``: pixels, the projection that lays them out, and their frame.

An environment map is a table of incoming radiance by direction.  ``EnvMap``
is a small immutable view: ``faces (F, H, W, C)`` float32 (``F = 6`` for a
cube, 1 otherwise), a :class:`~lightprobe.projections.Projection`, and a
``frame`` matrix with ``d_ours = frame @ d_stored`` (identity for maps in
lightprobe's frame; a tool's convention matrix for files read in its
convention; a rotation after :meth:`EnvMap.rotate`).  Rotations are free:
they only change ``frame``, and the pixels move once, when :meth:`EnvMap.to`
resamples.  The resampling engine (and with it numba) is imported by the
methods that resample, not with this module: building, measuring and saving
a map loads no kernel.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import LightprobeError
from .frames import rotation_matrix, unit_directions
from .projections import Cube, Projection, get_projection

# Texels per size**2 for each projection, for choosing a size that keeps the
# source's resolution.
_TEXELS_PER_SIZE2 = {"latlong": 0.5, "cube": 6.0, "isocube": 6.0, "paraboloid": 2.0 * np.pi / 4}
#: Texels per block of :meth:`EnvMap.integral`'s float64 sum.
_SUM_TEXELS = 1 << 14
#: Projections stored as GPU textures: their default size is a power of two.
_POWER_OF_TWO = ("latlong", "cube", "isocube", "octahedral", "paraboloid")


@dataclass(frozen=True, eq=False)
class EnvMap:
    """An environment map.

    Parameters
    ----------
    faces : (F, H, W, C) ndarray
        Linear radiance, float32.  ``F`` is 6 for cube maps, else 1.
    projection : Projection
        How texels map to directions.
    frame : (3, 3) ndarray, optional
        ``d_ours = frame @ d_stored``; identity by default.

    Examples
    --------
    >>> import numpy as np
    >>> from lightprobe.projections import LatLong
    >>> env = EnvMap.from_array(np.ones((32, 64, 3), np.float32), LatLong())
    >>> cube = env.to("cube", size=16)
    >>> cube.pixels.shape, bool(np.allclose(cube.pixels, 1))
    ((6, 16, 16, 3), True)
    >>> round(float(cube.integral()[0] / (4 * np.pi)), 6)
    1.0
    """

    faces: np.ndarray
    projection: Projection
    frame: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        faces = np.asarray(self.faces)
        if faces.ndim != 4 or faces.shape[3] < 1:
            raise LightprobeError(f"an EnvMap needs (F, H, W, C) pixels, got shape {faces.shape}")
        if faces.dtype != np.float32:
            faces = faces.astype(np.float32)
        self.projection.check_shape(faces.shape[:3])
        frame = np.asarray(self.frame, np.float64)
        if frame.shape != (3, 3) or not np.allclose(frame @ frame.T, np.eye(3), atol=1e-9):
            raise LightprobeError("an EnvMap frame must be an orthogonal 3x3 matrix")
        object.__setattr__(self, "faces", faces)
        object.__setattr__(self, "frame", frame)

    # ------------------------------------------------------------ building
    @classmethod
    def from_array(
        cls, pixels: np.ndarray, projection: str | Projection, frame: np.ndarray | None = None
    ) -> EnvMap:
        """Wrap ``(H, W)``, ``(H, W, C)`` or cube ``(6, N, N, C)`` pixels."""
        proj = get_projection(projection)
        a = np.asarray(pixels, np.float32)
        if a.ndim == 2:
            a = a[..., None]
        if proj.faces == 1 and a.ndim == 3:
            a = a[None]
        if a.ndim != 4:
            raise LightprobeError(
                f"cannot use pixels of shape {np.shape(pixels)} as a {proj.name} map"
            )
        return cls(a, proj, np.eye(3) if frame is None else frame)

    @classmethod
    def from_function(
        cls, fn, projection: str | Projection, size: int, supersample: int = 1
    ) -> EnvMap:
        """Tabulate ``fn(d (..., 3)) -> (..., C)`` over texels, averaging
        ``supersample x supersample`` points per texel, a band of rows at a
        time (:data:`lightprobe.resample.BAND_TEXELS`): beyond the result,
        memory is one band's."""
        from . import resample as rs

        proj = get_projection(projection)
        shape = proj.shape(size)
        f, h, w = shape
        k = max(int(supersample), 1)
        offsets = (np.arange(k) + 0.5) / k - 0.5
        areas = rs.area_table(proj, shape)
        out = None
        for face, y0, y1 in rs.bands(shape):
            _, y, x = np.meshgrid([face], np.arange(y0, y1), np.arange(w), indexing="ij")
            acc = None
            for oy in offsets:
                for ox in offsets:
                    u, v = proj.pixel_to_uv(x + ox, y + oy, shape)
                    d, _ = proj.from_uv(np.full(x.shape, face), u, v)
                    val = np.asarray(fn(d), np.float64)
                    acc = val if acc is None else acc + val
            acc = acc / (k * k)
            if acc.ndim == 3:
                acc = acc[..., None]
            texels = (face * h + np.arange(y0, y1))[:, None] * w + np.arange(w)
            valid = rs.texel_areas(areas, w, texels) > 0
            if out is None:
                out = np.empty((*shape, acc.shape[-1]), np.float32)
            out[face, y0:y1] = (acc[0] * valid[..., None]).astype(np.float32)
        return cls(out, proj)

    # ---------------------------------------------------------- properties
    @property
    def pixels(self) -> np.ndarray:
        """``(H, W, C)``, or ``(6, N, N, C)`` for a cube."""
        return self.faces if self.projection.faces > 1 else self.faces[0]

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(F, H, W)``."""
        return self.faces.shape[:3]

    @property
    def size(self) -> int:
        """The ``--size`` value of this map (lat-long width, cube face edge...)."""
        return self.projection.size_of(self.shape)

    @property
    def channels(self) -> int:
        return self.faces.shape[3]

    def solid_angles(self) -> np.ndarray:
        """Exact solid angle of every texel, ``(F, H, W)`` float64; sums to 4π."""
        return self.projection.solid_angles(self.shape)

    def directions(self) -> np.ndarray:
        """Direction of every texel centre in lightprobe's frame, ``(F, H, W, 3)``."""
        d, _ = self.projection.directions(self.shape)
        return d @ self.frame.T

    def integral(self) -> np.ndarray:
        """``∫ L dω`` per channel, float64 ``(C,)``.

        Summed in float64 a block of :data:`_SUM_TEXELS` texels at a time
        (a matrix-vector product each): faster than ``einsum`` with its
        float64 accumulator, and a block's copy stays in cache.
        """
        area = self.solid_angles().ravel()
        flat = self.faces.reshape(-1, self.channels)
        out = np.zeros(self.channels)
        for i in range(0, area.size, _SUM_TEXELS):
            out += area[i : i + _SUM_TEXELS] @ flat[i : i + _SUM_TEXELS].astype(np.float64)
        return out

    # ---------------------------------------------------------- operations
    def rotate(self, yaw: float = 0.0, pitch: float = 0.0, roll: float = 0.0) -> EnvMap:
        """Turn the environment (degrees, see :func:`~lightprobe.frames.rotation_matrix`).

        Free: only the frame changes; pixels move when the map is resampled.
        """
        return self.transform(rotation_matrix(yaw, pitch, roll))

    def transform(self, matrix: np.ndarray) -> EnvMap:
        """Apply an orthogonal matrix to the environment: content at ``d`` moves to ``M d``."""
        return EnvMap(self.faces, self.projection, np.asarray(matrix, np.float64) @ self.frame)

    def to(
        self,
        projection: str | Projection,
        size: int | None = None,
        *,
        frame: np.ndarray | None = None,
        kmax: int | None = None,
        preserve_energy: bool = True,
    ) -> EnvMap:
        """Resample into another projection (area-filtered, seam-aware).

        Parameters
        ----------
        projection : str or Projection
            Target parameterization.
        size : int, optional
            Lat-long width, cube face edge, or side of a square projection.
            By default the size that keeps about as many texels as the source.
        frame : (3, 3) ndarray, optional
            Frame of the result (``d_ours = frame @ d_stored``); identity by
            default, i.e. the result is in lightprobe's frame.
        kmax : int, optional
            Most samples along the short axis of a texel's footprint
            (:data:`lightprobe.resample.KMAX` by default).
        preserve_energy : bool
            Rescale each channel so ``∫ L dω`` is exactly the source's.
        """
        proj = get_projection(projection)
        size = self.default_size(proj) if size is None else size
        shape = proj.shape(size)
        out_frame = np.eye(3) if frame is None else np.asarray(frame, np.float64)
        m = self.plan_matrix(out_frame)
        if proj == self.projection and shape == self.shape and np.allclose(m, np.eye(3)):
            return EnvMap(self.faces, proj, out_frame)
        from . import sparse

        kmax = sparse.KMAX if kmax is None else kmax
        # A cached plan applied with numpy where that beats importing numba.
        out = sparse.convert(self.faces, self.projection, proj, shape, m, kmax, preserve_energy)
        if out is None:  # the kernels' way: its cached plan is read while numba imports
            sparse.prefetch(self.projection, self.shape, proj, shape, m, kmax)
            try:
                from . import resample as rs

                out = rs.resample(self.faces, self.projection, proj, shape, m, kmax,
                                  preserve_energy)  # fmt: skip
            finally:
                sparse.drop_prefetched()
        return EnvMap(out, proj, out_frame)

    def plan_matrix(self, frame: np.ndarray | None = None) -> np.ndarray:
        """The matrix a conversion of this map into ``frame`` (ours by default)
        maps its output's stored directions by: output-stored -> ours ->
        this map's stored; what :meth:`to` keys its plan by."""
        return self.frame.T @ (np.eye(3) if frame is None else np.asarray(frame, np.float64))

    def matched_size(self, projection: Projection) -> int:
        """The size of ``projection`` holding about as many texels as this map."""
        n = int(np.count_nonzero(self.solid_angles()))
        per = _TEXELS_PER_SIZE2.get(projection.name, np.pi / 4 if projection.has_boundary else 1.0)
        size = max(int(round(np.sqrt(n / per) / 2)) * 2, 2)
        return size

    def default_size(self, projection: Projection) -> int:
        """The size :meth:`to` gives ``projection`` when none is asked for:
        :meth:`matched_size`, rounded to the nearest power of two (on a log
        scale, so within a factor of 2 of the texel count) for lat-long widths
        and cube, octahedral and paraboloid faces, the sizes GPUs want."""
        proj = get_projection(projection)
        size = self.matched_size(proj)
        if proj.name in _POWER_OF_TWO:
            size = 1 << max(int(round(np.log2(size))), 1)
        return size

    def sample(self, directions: np.ndarray) -> np.ndarray:
        """Radiance ``(..., C)`` seen along ``directions (..., 3)`` (our frame), bilinear."""
        from . import resample as rs

        return rs.sample(self.faces, self.projection, unit_directions(directions) @ self.frame)

    def sample_directions(self, n: int, rng=None):
        """``n`` directions drawn ∝ luminance, with their radiance and pdf.

        See :func:`lightprobe.sampling.sample_directions`: returns directions
        ``(n, 3)`` (our frame), the drawn texels' radiance ``(n, C)`` float32
        and the density per steradian ``(n,)``; ``rng`` is a
        ``numpy.random.Generator`` or a seed.
        """
        from .sampling import sample_directions

        return sample_directions(self, n, rng)

    def __repr__(self) -> str:
        f, h, w = self.shape
        dims = f"6x{h}x{w}" if isinstance(self.projection, Cube) else f"{w}x{h}"
        return f"EnvMap({self.projection.name} {dims}, {self.channels} channels)"
