"""Render a planar textured pattern through a camera model: exact geometry, endoscope photometry.

Geometry
--------
For every output pixel the renderer takes ``supersample x supersample`` sub-pixel samples. Each
sample's viewing ray is intersected with the pattern plane ``z = 0`` of the ``grid`` frame, the hit
point (mm) is mapped to texture pixels with ``T_texture_grid``, the texture is sampled bilinearly
(``cv2.remap``, ``INTER_LINEAR``) and the sub-samples are box-averaged (``cv2.resize``, ``INTER_AREA``,
an exact mean for an integer factor). Pixel coordinates follow OpenCV: the centre of pixel ``(0, 0)``
is at ``(0, 0)``.

Rays come from a :class:`~endolab.sim.rays.RayModel`: a base camera (``K`` + distortion) seen through a
pixel homography ``H_img_base`` (identity; an :class:`~endolab.camera.ImageRotation`, paper 000
Eq. 3-5; or an oblique scope's exact ``K Rot(n, -theta) K^-1`` for any axis, ideal or tilted). The
undistorted normalised coordinates ``x_u`` of a lattice of base pixels are computed once per base
camera and kept (``functools.lru_cache`` keyed by the hashable ``CameraModel``), since the iterative
undistortion of a frame's rays dominated the run time (radtan: about 0.35 s at ``map_step_px=2``).
Per frame only this is left:

1. output lattice node ``u`` -> base pixel ``H^-1 u`` -> ``x_u`` (for ``H = I`` the cached lattice
   itself; otherwise bilinear lookup in the cached lattice, 2 px spacing, whose interpolation error is
   below 1e-3 px for the laparoscope lenses used here: ``x_u`` is smooth, its second derivative is about
   ``6 |k1| r / f^2``);
2. the ray ``d = (x_u, 1)`` meets the plane where ``(x, y, 1) ~ [r1 r2 t]^-1 d`` (a 3 x 3 homography of
   the pose, ``p_cam = x r1 + y r2 + t``), in front of the camera iff the third coordinate is > 0;
   texture coordinates ``T_texture_grid (x, y, 1)``;
3. bilinear resize of the lattice's texture coordinates to the sub-sample positions, ``cv2.remap``,
   ``INTER_AREA`` downsampling (tile by tile, only over the tiles' parts inside the field of view,
   whose mask overwrites the rest), photometry.

The lattice has nodes every ``map_step_px`` output px; the map between them is interpolated (at step 2
within 0.015 texel, p99 0.008, of exact per-sample rays on a tilted 1280 x 720 radtan render; images at
step 1 and 2 differ by at most 2 grey levels, ``tests/test_patterns.py``). Sub-samples next to a node
whose ray misses the plane (or leaves the lens model's validity region) are background. A generic
ray function ``rays(pixels (N, 2)) -> (N, 3)`` is also accepted; it is evaluated on the lattice every
call (no cache).

Mip-mapped sampling (``supersample="mip"`` or ``"trilinear"``, opt-in)
-----------------------------------------------------------------------
One bilinear sample per pixel from a level of a mip-map pyramid of the texture (exact 2 x 2 box means,
padded with ``background``; built once per read-only texture and cached), the level chosen from the
pixel footprint (texels per pixel from the lattice's texture coordinates, :data:`MIP_TEXELS_PER_PX`).
The image is sampled in 256 x 144 px tiles, each only over its part of the field of view (the mask
overwrites the rest: ``tests/test_sim_render.py`` checks the frames are identical), with its maps
interpolated from the lattice at the tile's level (:class:`_TileMaps`).

* ``"mip"``: one level per tile, so that a tile sees 0.9-1.8 texels per pixel. Corner rms error on
  noise-free plate renders 0.109 px against 0.064 px for ``supersample=3`` (PnP within 0.009 mm /
  0.012 deg), and tile seams: three ``tests/test_patterns.py`` checks (partial-chessboard labelling,
  board-size refusal) fail with it as the default.
* ``"trilinear"``: every pixel blends the two levels around its own footprint (weights
  ``1 - |lambda - l|``, ``cv2.blendLinear``, rounded to 8 bits as ``supersample=3``'s box average
  is), twice the remap work. Corner rms 0.103 px (PnP within 0.007 mm / 0.011 deg); every
  render-detect-solve check of ``tests/test_patterns.py`` and ``tests/test_sim_render.py`` passes
  with it as the default, and the full-view chessboard and ChArUco PnP tests run with it permanently
  (their ``sampling`` parameter). A blurrier ``MIP_TEXELS_PER_PX`` of 1.0 lowers the rms to 0.081 px
  but loses 1.5 % of the corners (far markers no longer decode).

Speeds from ``python -m benchmarks render`` (one core, 1280 x 720, CPU time: the minimum of 31
frames, the range over four runs on this project's 2-core VM; the medians were 5-25 % higher, with the
VM's neighbours), for geometry only, with item 4's photometry (lighting, vignetting, field of view,
blur 0.8 px, noise 2 DN) and with the clean condition's JPEG q90 on top:

=================  ==============  ==============  ==============
``supersample``    geometry        item 4          clean
=================  ==============  ==============  ==============
``"mip"``          7.8-8.2 ms      11.5-12.6 ms    15.7-16.7 ms
``"trilinear"``    14.5-16.0 ms    17.8-18.8 ms    21.9-22.7 ms
``2``              19.5-21.4 ms    23.7-25.3 ms    27.3-30.1 ms
``3``              41.1-42.5 ms    42.8-44.9 ms    46.6-51.0 ms
=================  ==============  ==============  ==============

Corner precision of each mode: ``python -m benchmarks render_precision``. Neither mip mode is the
default: ``supersample=3`` has the smallest scatter, and the experiments and the recorded sessions in
``data/`` were made with it (a default change would change their numbers).

Opaque boards: the texture is printed on the grid's ``-z`` side (``endolab.patterns``: z points into
the print). A camera on the ``+z`` side sees the board's back, rendered as a uniform ``back_value``
(plate material) over the texture's extent, or refused with ``back_value=None``. A board entirely
behind the camera (the camera looking away) raises :class:`~endolab.errors.InputError`.

Photometry (``lighting``, optional; off = the flat texture, as before)
---------------------------------------------------------------------
A Lambertian board lit by a point light at the scope tip (the camera centre; the light guide exits
beside the objective), imaged with natural vignetting::

    E(u) = rho(u) * cos(i) / d^2 * cos^4(alpha) * V_rim(r)

``rho`` the texture's reflectance (255 = white), ``d`` the distance from the tip to the hit point
(mm), ``i`` the angle of incidence (the light and the camera are co-located, so it is also the
viewing angle), ``alpha`` the ray's angle from the optical axis (the cos^4 law of natural
vignetting: Kang and Weiss 2000; Goldman 2010 section 2), and ``V_rim`` an optional radial polynomial
``1 + a1 r^2 + a2 r^4 + ...`` (Goldman 2010, Eq. 7) in the radius ``r`` relative to the field-of-view
circle (or to the half diagonal without one), for the extra rim darkening of a scope's optics. The
rays that miss the board see the background as if it lay in the board's plane (a board on a table)
with reflectance ``background / 255``. The study's renderer (``specs/single_image_calibration.md``
section 5.1) used the same terms: "point-light 1/d^2 times cos(incidence) illumination, rim
vignetting, soft circular FOV mask clipped by the sensor". Exposure: automatic by default (the 98th
percentile of ``E / rho`` over the visible field is set to ``white_dn``, as an endoscope's auto
exposure keeps highlights from clipping), or fixed for a white, fronto-parallel board on the axis at
``exposure_distance_mm``.

Then, in this order: the circular field of view (a linear ramp ``fov_soft_px`` wide, ``border_value``
outside), Gaussian blur (``blur_sigma_px``), sensor noise, rounding to 8 bits, optional JPEG. Noise:
signal-dependent shot noise ``N(0, S / gain_e_per_dn)`` (S the signal in DN; Poisson statistics of the
photo-electrons in the Gaussian limit, EMVA 1288) when ``gain_e_per_dn`` is given, plus
signal-independent Gaussian read noise ``N(0, noise_sigma_dn^2)``. The study's "clean" / "hard"
conditions are Gaussian (noise 2 / 5 DN) and are :data:`CONDITIONS` here; :data:`PRESETS` are the
three papers' frames.

References: S. B. Kang, R. Weiss, "Can we calibrate a camera using an image of a flat, textureless
Lambertian surface?", ECCV 2000 (cos^4 off-axis falloff); D. B. Goldman, "Vignette and exposure
calibration and compensation", IEEE TPAMI 32(12), 2010 (cos^4 law and the radial polynomial model);
EMVA Standard 1288 release 4.0 (photon transfer: shot noise variance = signal / gain).
Defaults and their sources: ``docs/simulation_parameters.md``, section "Rendering".
"""

from __future__ import annotations

import functools
import math
import weakref
from dataclasses import dataclass, field

import cv2
import numpy as np

from .._validate import as_float_array, check_positive, check_rng
from ..camera import CameraModel, undistort_points
from ..errors import InputError
from .endoscopes import FORWARD_0, OBLIQUE_30, webcam_640x480_camera
from .rays import RayModel

__all__ = [
    "Lighting",
    "Conditions",
    "RenderPreset",
    "CONDITIONS",
    "PRESETS",
    "get_preset",
    "render_plane",
    "render_pattern",
    "texture_px_per_mm",
    "clear_ray_cache",
]

_FAR = -1.0e6  # texture coordinate for rays that miss the plane: remap returns the background
_PAD_QUANTUM = 32  # the cached base lattice grows in steps of this many nodes per side


# --------------------------------------------------------------------------------------------------
# photometry parameters, conditions and presets


@dataclass(frozen=True)
class Lighting:
    """Illumination and vignetting of :func:`render_plane` (module docstring, "Photometry").

    Parameters
    ----------
    point_light : bool
        Point light at the camera centre: ``cos(i) / d^2``.
    natural_vignetting : bool
        The cos^4 law in the ray's angle from the optical axis.
    rim_coeffs : tuple of float
        ``(a1, a2, ...)`` of ``V_rim = 1 + a1 r^2 + a2 r^4 + ...`` (Goldman 2010), ``r`` relative to the
        field-of-view radius; ``()`` = no extra rim term. Must keep ``V_rim > 0`` on the image.
    white_dn : float
        Grey level (DN) of a white surface at the exposure's reference (0 < white_dn <= 255).
    exposure_distance_mm : float or None
        None: automatic exposure (``metering_percentile`` of the illumination over the visible field
        is set to ``white_dn``); a distance: fixed exposure for a white fronto-parallel board there.
    metering_percentile : float
        Percentile (0-100] of the automatic exposure.
    """

    point_light: bool = True
    natural_vignetting: bool = True
    rim_coeffs: tuple = ()
    white_dn: float = 235.0
    exposure_distance_mm: float | None = None
    metering_percentile: float = 98.0

    def __post_init__(self):
        coeffs = tuple(float(c) for c in np.atleast_1d(as_float_array(self.rim_coeffs, "rim_coeffs")))
        object.__setattr__(self, "rim_coeffs", coeffs)
        white = check_positive(self.white_dn, "white_dn")
        if white > 255:
            raise InputError(f"white_dn must be a grey level in (0, 255]; got {self.white_dn!r}")
        if self.exposure_distance_mm is not None:
            check_positive(self.exposure_distance_mm, "exposure_distance_mm")
        p = check_positive(self.metering_percentile, "metering_percentile")
        if p > 100:
            raise InputError(f"metering_percentile must be in (0, 100]; got {self.metering_percentile!r}")


@dataclass(frozen=True)
class Conditions:
    """Image degradations: blur, Gaussian noise, JPEG.

    Parameters
    ----------
    name : str
    blur_sigma_px : float
        Gaussian blur sigma (px).
    noise_sigma_dn : float
        Gaussian (read) noise standard deviation (grey levels).
    jpeg_quality : int or None
        JPEG quality 1-100, or None for no compression.
    source : str
    """

    name: str
    blur_sigma_px: float
    noise_sigma_dn: float
    jpeg_quality: int | None
    source: str = ""

    def options(self) -> dict:
        """Keyword options of :func:`render_plane`."""
        return {
            "blur_sigma_px": self.blur_sigma_px,
            "noise_sigma_dn": self.noise_sigma_dn,
            "jpeg_quality": self.jpeg_quality,
        }


_STUDY = "specs/single_image_calibration.md section 5.1 (the feasibility study's rendered images)"
CONDITIONS: dict[str, Conditions] = {
    "ideal": Conditions("ideal", 0.0, 0.0, None, "no degradation (exact-recovery tests)"),
    "clean": Conditions("clean", 0.8, 2.0, 90, _STUDY + ": 'Clean: blur 0.8 px, noise 2 DN, JPEG q90'"),
    "hard": Conditions("hard", 1.6, 5.0, 70, _STUDY + ": 'Hard: blur 1.6 px, noise 5 DN, JPEG q70'"),
}
"""The study's two degradation levels and a noiseless one."""


@dataclass(frozen=True, eq=False)
class RenderPreset:
    """A paper's video frame: size, a camera, the scope's field of view, lighting and degradations.

    Attributes
    ----------
    name : str
    camera : CameraModel
        Default camera of that frame size (``camera.image_size`` is the preset's size).
    fov_radius_px : float or None
        Radius of the scope's circular field of view (px), centred on the imaged optical axis; None
        for a camera without a scope's field stop.
    fov_soft_px : float
        Width of its edge ramp (px).
    lighting : Lighting
    conditions : Conditions
        Default degradations.
    source : str
    """

    name: str
    camera: CameraModel
    fov_radius_px: float | None
    fov_soft_px: float
    lighting: Lighting
    conditions: Conditions
    source: str = ""

    @property
    def image_size(self) -> tuple[int, int]:
        """``(width, height)`` (px)."""
        return self.camera.image_size

    def fov_circle(self, camera=None):
        """``((cx, cy), radius)`` centred where ``camera`` (a CameraModel or RayModel; default the
        preset's) images its optical axis, or None."""
        if self.fov_radius_px is None:
            return None
        rays = _as_ray_model(self.camera if camera is None else camera)
        c = rays.principal_point_px
        return (float(c[0]), float(c[1])), float(self.fov_radius_px)

    def options(self, conditions: str | Conditions | None = None, camera=None) -> dict:
        """Keyword options of :func:`render_plane` for this preset.

        Parameters
        ----------
        conditions : str or Conditions, optional
            A key of :data:`CONDITIONS` or a :class:`Conditions`; default the preset's.
        camera : CameraModel or RayModel, optional
            Where to centre the field of view (an oblique scope's turns with the head).

        Returns
        -------
        dict
        """
        cond = _conditions(self.conditions if conditions is None else conditions)
        opts = {
            "lighting": self.lighting,
            "fov_circle": self.fov_circle(camera),
            "fov_soft_px": self.fov_soft_px,
        }
        opts.update(cond.options())
        return opts


def _conditions(value) -> Conditions:
    if isinstance(value, Conditions):
        return value
    if value not in CONDITIONS:
        raise InputError(f"conditions must be one of {sorted(CONDITIONS)} or a Conditions; got {value!r}")
    return CONDITIONS[value]


_FOV_NOTE = (
    "ASSUMPTION (no paper gives it): a circle centred on the imaged optical axis, "
    "clipped by the sensor as in the study's renders"
)
PRESETS: dict[str, RenderPreset] = {
    "paper000": RenderPreset(
        "paper000",
        OBLIQUE_30.camera,
        560.0,
        1.5,
        Lighting(),
        CONDITIONS["clean"],
        "paper 000: 1280 x 720 (Stryker 1188 HD); camera: endoscopes.OBLIQUE_30 (Viking data); fov 560 px: "
        + _FOV_NOTE,
    ),
    "paper001": RenderPreset(
        "paper001",
        FORWARD_0.camera,
        270.0,
        1.5,
        Lighting(),
        CONDITIONS["clean"],
        "paper 001: 720 x 576 at 30 fps; camera: endoscopes.FORWARD_0 (Viking data); fov 270 px: "
        + _FOV_NOTE,
    ),
    "paper002": RenderPreset(
        "paper002",
        webcam_640x480_camera(),
        None,
        1.5,
        Lighting(),
        CONDITIONS["clean"],
        "paper 002: two 640 x 480 mini CMOS cameras (no scope optics, so no field-stop circle); camera: "
        "SciKit-Surgery bard-data webcam calibration",
    ),
}
"""Frames of the three papers: 1280 x 720 (paper 000), 720 x 576 (paper 001), 640 x 480 (paper 002)."""


def get_preset(name: str) -> RenderPreset:
    """The :data:`PRESETS` entry ``name`` (``"paper000"``, ``"paper001"``, ``"paper002"``)."""
    if name not in PRESETS:
        raise InputError(f"preset must be one of {sorted(PRESETS)}; got {name!r}")
    return PRESETS[name]


# --------------------------------------------------------------------------------------------------
# argument checks


def _check_T(T) -> np.ndarray:
    T = as_float_array(T, "T_cam_grid", (4, 4))
    R = T[:3, :3]
    if (
        not np.allclose(T[3], [0, 0, 0, 1])
        or np.abs(R.T @ R - np.eye(3)).max() > 1e-6
        or np.linalg.det(R) <= 0
    ):
        raise InputError(
            "T_cam_grid must be a rigid transform (orthonormal rotation, det +1, last row 0 0 0 1)"
        )
    return T


def _int_at_least(value, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < minimum:
        raise InputError(f"{name} must be an integer >= {minimum}; got {value!r}")
    return int(value)


def _grey(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= int(value) <= 255:
        raise InputError(f"{name} must be a grey value 0..255; got {value!r}")
    return int(value)


def _check_texture(texture_img) -> np.ndarray:
    tex = np.asarray(texture_img)
    if tex.ndim != 2 or tex.dtype != np.uint8:
        raise InputError(f"texture_img must be a 2-D uint8 image; got shape {tex.shape}, dtype {tex.dtype}")
    if max(tex.shape) > 32767:
        raise InputError(
            f"texture_img is {tex.shape[1]} x {tex.shape[0]} px; cv2.remap needs <= 32767 px per side: "
            "lower px_per_mm"
        )
    return tex


def _as_ray_model(rays) -> RayModel:
    if isinstance(rays, RayModel):
        return rays
    if isinstance(rays, CameraModel):
        return RayModel.of_camera(rays)
    raise InputError(f"expected a CameraModel or RayModel; got {type(rays).__name__}")


# --------------------------------------------------------------------------------------------------
# ray lattice (cached per base camera)


def _lattice(w: int, h: int, step: int) -> tuple[float, int, int]:
    """Origin ``a`` (px) and node counts of the lattice ``a + step * i`` covering a ``w x h`` image."""
    a = -0.5 * (1 + step)
    return a, int(math.ceil((w + step) / step)) + 2, int(math.ceil((h + step) / step)) + 2


def _undistort_lattice(base: CameraModel, step: int, pad: int) -> np.ndarray:
    """Undistorted normalised coordinates ``x_u`` (ny + 2 pad, nx + 2 pad, 2) at the base-camera lattice
    nodes ``a + step * (i - pad)`` px (as :func:`_lattice`); NaN where the lens model is not valid."""
    w, h = base.image_size
    a, nx, ny = _lattice(w, h, step)
    gx, gy = np.meshgrid(a + step * np.arange(-pad, nx + pad), a + step * np.arange(-pad, ny + pad))
    xu = undistort_points(np.column_stack([gx.ravel(), gy.ravel()]), base, outside="nan")
    return xu.reshape(gx.shape + (2,))


@functools.lru_cache(maxsize=8)
def _base_directions(base: CameraModel, step: int) -> np.ndarray:
    """Ray directions ``(x_u, y_u, 1)`` (ny, nx, 3) at the output lattice nodes of an unrotated camera."""
    xu = _undistort_lattice(base, step, 0)
    d = np.concatenate([xu, np.ones(xu.shape[:2] + (1,))], axis=-1)
    d.setflags(write=False)
    return d


@functools.lru_cache(maxsize=8)
def _base_complex(base: CameraModel, step: int, pad: int) -> np.ndarray:
    """``x_u + i y_u`` (complex64, flattened (ny + 2 pad) * (nx + 2 pad)) for the bilinear lookup: one
    8-byte gather per neighbour (float32 precision, about 1e-4 px)."""
    xu = _undistort_lattice(base, step, pad)
    z = (xu[..., 0] + 1j * xu[..., 1]).astype(np.complex64)
    z.setflags(write=False)
    return z


def clear_ray_cache() -> None:
    """Forget the cached ray lattices (to measure the first-frame cost, or to free memory)."""
    _base_directions.cache_clear()
    _base_complex.cache_clear()
    _camera_rays.cache_clear()


def _lattice_pixels(w: int, h: int, step: int) -> np.ndarray:
    a, nx, ny = _lattice(w, h, step)
    gx, gy = np.meshgrid(a + step * np.arange(nx), a + step * np.arange(ny))
    return np.stack([gx, gy], axis=-1)


@functools.lru_cache(maxsize=8)
def _lattice_points(w: int, h: int, step: int) -> np.ndarray:
    """The lattice nodes as pixels ``(u, v)``, (ny * nx, 1, 2) float64, read-only."""
    pts = np.ascontiguousarray(_lattice_pixels(w, h, step).reshape(-1, 1, 2))
    pts.setflags(write=False)
    return pts


def _lookup(rays: RayModel, step: int) -> np.ndarray:
    """Directions ``(x_u, 1)`` (ny, nx, 3) at the output lattice nodes of a non-identity ray model: bilinear
    lookup of ``x_u`` in the cached base lattice at ``H^-1 u`` (grown as needed to cover it)."""
    w, h = rays.image_size
    a, nx, ny = _lattice(w, h, step)
    # lattice index of the base pixel H^-1 u: (H^-1 u - a) / step, a homography of u
    A = np.array([[1.0 / step, 0.0, -a / step], [0.0, 1.0 / step, -a / step], [0.0, 0.0, 1.0]])
    A = A @ np.linalg.inv(rays.H_img_base)
    pts = _lattice_points(w, h, step)
    fx, fy = (c.ravel() for c in cv2.split(cv2.perspectiveTransform(pts, A)))
    if A[2, 0] == 0.0 and A[2, 1] == 0.0:  # affine (an image rotation): every node in front
        ok = None if A[2, 2] > 0 else np.zeros(len(fx), bool)
    else:  # in front where w = A_2 (u, v, 1) > 0 (perspectiveTransform writes 0 for |w| <= eps)
        u, v = pts[:, 0, 0], pts[:, 0, 1]
        ok = A[2, 0] * u + A[2, 1] * v + A[2, 2] > 1e-15
    if ok is not None and not ok.all():
        fx, fy = np.where(ok, fx, np.nan), np.where(ok, fy, np.nan)
    with np.errstate(invalid="ignore"):
        lo = min(np.nanmin(fx, initial=np.inf), np.nanmin(fy, initial=np.inf))
        hi_x, hi_y = np.nanmax(fx, initial=-np.inf), np.nanmax(fy, initial=-np.inf)
    over = max(-lo, hi_x - (nx - 1), hi_y - (ny - 1), 0.0) if np.isfinite(lo) else 0.0
    pad = min(int(math.ceil(over / _PAD_QUANTUM)) * _PAD_QUANTUM, 4 * max(nx, ny))
    grid = _base_complex(rays.base, step, pad).reshape(ny + 2 * pad, nx + 2 * pad)
    z = _bilinear(grid, fx + pad, fy + pad)
    d = np.empty((len(z), 3))
    d[:, 0], d[:, 1], d[:, 2] = z.real, z.imag, 1.0
    return d.reshape(ny, nx, 3)


def _bilinear(grid: np.ndarray, fx: np.ndarray, fy: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of ``grid`` (H, W) at fractional indices (N,) (x along W); NaN outside."""
    H, W = grid.shape
    with np.errstate(invalid="ignore"):
        inside = (fx >= 0) & (fx <= W - 1) & (fy >= 0) & (fy <= H - 1)  # False for NaN
    everywhere = bool(inside.all())
    x = fx if everywhere else np.where(inside, fx, 0.0)
    y = fy if everywhere else np.where(inside, fy, 0.0)
    x0 = np.minimum(x.astype(np.intp), W - 2)
    y0 = np.minimum(y.astype(np.intp), H - 2)
    ax, ay = (x - x0).astype(np.float32), (y - y0).astype(np.float32)
    flat = grid.ravel()
    i = y0 * W + x0
    z00, z01, z10, z11 = (np.take(flat, i + k) for k in (0, 1, W, W + 1))  # np.take: 2x fancy indexing
    top = z00 + ax * (z01 - z00)
    bottom = z10 + ax * (z11 - z10)
    out = top + ay * (bottom - top)
    if not everywhere:
        out[~inside] = complex(np.nan, np.nan)
    return out


def _lattice_directions(rays, w: int, h: int, step: int) -> np.ndarray:
    """Ray directions (ny, nx, 3) in the camera frame at the output lattice nodes (NaN: no ray)."""
    if isinstance(rays, RayModel):
        return _base_directions(rays.base, step) if rays.is_identity else _lookup(rays, step)
    pix = _lattice_pixels(w, h, step)
    d = np.asarray(rays(pix.reshape(-1, 2)), dtype=float)
    if d.shape != (pix.shape[0] * pix.shape[1], 3):
        raise InputError(f"rays(pixels (N, 2)) must return directions of shape (N, 3); got {d.shape}")
    return d.reshape(pix.shape[:2] + (3,))


# --------------------------------------------------------------------------------------------------
# geometry of one frame


def _plane_homography(T: np.ndarray) -> np.ndarray:
    """``[r1 r2 t]^-1``: camera-frame direction -> homogeneous grid-plane point ``(x, y, 1) / lambda``."""
    Hp = np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]])
    if abs(np.linalg.det(Hp)) < 1e-9 * max(1.0, np.linalg.norm(T[:3, 3])) ** 2:
        raise InputError(
            "the camera lies in the board's plane (it sees the board edge-on); move it off the plane"
        )
    return np.linalg.inv(Hp)


def _check_in_front(T: np.ndarray, T_tex: np.ndarray, tex_shape) -> None:
    """Raise if the whole textured rectangle lies behind the camera (the camera looks away from it)."""
    ht, wt = tex_shape
    corners_tex = np.array(
        [[-0.5, -0.5, 1], [wt - 0.5, -0.5, 1], [-0.5, ht - 0.5, 1], [wt - 0.5, ht - 0.5, 1]]
    )
    xy = (corners_tex @ np.linalg.inv(T_tex).T)[:, :2]
    z = xy @ T[2, :2] + T[2, 3]
    if np.all(z <= 0):
        raise InputError(
            f"the board lies behind the camera (its corners are at z = {np.round(z, 1).tolist()} mm in cam): "
            "the camera is looking away from it; check T_cam_grid (p_cam = T_cam_grid @ p_grid)"
        )


def _texture_lattice(d: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Texture coordinates (ny, nx, 2) of directions ``d`` under ``G = T_texture_grid [r1 r2 t]^-1``;
    ``_FAR`` where the ray misses the plane (behind the camera, parallel, or no ray).

    One ``cv2.perspectiveTransform`` pass of the 4 x 4 map ``d -> (G_0 d, G_1 d, 1, G_2 d)``: it returns
    ``(u, v, 1 / w)``, and 0 for ``|w| <= DBL_EPSILON`` or NaN, so ``1 / w > 0`` is "in front"."""
    M = np.zeros((4, 4))
    M[0, :3], M[1, :3], M[3, :3], M[2, 3] = G[0], G[1], G[2], 1.0
    P = cv2.perspectiveTransform(np.ascontiguousarray(d, dtype=float).reshape(-1, 1, 3), M).reshape(d.shape)
    uv = np.empty(d.shape[:2] + (2,))
    cv2.mixChannels([P], [uv], [0, 0, 1, 1])  # (u, v), contiguous (numpy's strided copy is 5x slower)
    with np.errstate(invalid="ignore"):
        finite = np.abs(uv) < 1e12  # False for NaN; (ny, nx, 2) bool, read pairwise as uint16 below
        ok = (P[..., 2] > 0) & (finite.view(np.uint16)[..., 0] == 0x0101)
    if not ok.all():
        uv[~ok] = _FAR
    return uv


def _upsample(lat: np.ndarray, ss: int, step: int, w: int, h: int) -> np.ndarray:
    """Bilinearly resize lattice values to every sub-sample centre, (ss * h, ss * w, C), float32.

    Lattice nodes ``x_i = a + i * step`` (output px), ``a = -(1 + step) / 2``; ``cv2.resize`` maps
    destination ``X`` to source ``(X + 0.5) n / m - 0.5``, which with ``m = n * ss * step`` and a crop
    of ``ss * step`` samples puts sub-sample ``J`` (centre ``(J + 0.5) / ss - 0.5``) exactly on it.
    """
    ny, nx = lat.shape[:2]
    crop = ss * step
    if crop == 1:
        return np.ascontiguousarray(lat[1 : 1 + h, 1 : 1 + w], dtype=np.float32)
    out = cv2.resize(lat.astype(np.float32), (nx * crop, ny * crop), interpolation=cv2.INTER_LINEAR)
    return out[crop : crop + ss * h, crop : crop + ss * w]


def _subsample_map(uv: np.ndarray, ss: int, step: int, w: int, h: int) -> np.ndarray:
    """Texture maps at the sub-samples; a node that misses keeps its neighbourhood far (background)."""
    maps = _upsample(uv, ss, step, w, h)
    miss = (uv[..., 0] <= _FAR / 2).astype(np.uint8)
    if miss.any():
        ny, nx = miss.shape
        crop = ss * step
        far = cv2.resize(
            cv2.dilate(miss, np.ones((3, 3), np.uint8)),
            (nx * crop, ny * crop),
            interpolation=cv2.INTER_NEAREST,
        )[crop : crop + ss * h, crop : crop + ss * w]
        maps[far > 0] = _FAR
    return maps


@functools.lru_cache(maxsize=4)
def _uniform(shape: tuple[int, int], value: int) -> np.ndarray:
    img = np.full(shape, value, np.uint8)
    img.setflags(write=False)
    return img


_TRANSPOSED: list = []  # [(weakref to a read-only texture, its transpose)], the last few


def _transposed(tex: np.ndarray) -> np.ndarray | None:
    """A read-only texture's transpose (cached); None for writeable textures (they could change)."""
    if tex.flags.writeable:
        return None
    for ref, tex_t in _TRANSPOSED:
        if ref() is tex:
            return tex_t
    tex_t = np.ascontiguousarray(tex.T)
    tex_t.setflags(write=False)
    _TRANSPOSED[:] = [(weakref.ref(tex), tex_t)] + _TRANSPOSED[:3]
    return tex_t


def _along_columns(uv: np.ndarray) -> bool:
    """True if moving along an output row moves mostly along texture columns (a view rolled by more
    than 45 deg): ``cv2.remap`` then reads the texture across its rows, about twice as slowly."""
    ny, nx = uv.shape[:2]
    a, b = uv[ny // 2, nx // 2 - 1], uv[ny // 2, nx // 2 + 1]
    if a[0] <= _FAR / 2 or b[0] <= _FAR / 2:
        return False
    return bool(abs(b[1] - a[1]) > abs(b[0] - a[0]))


def _remap(tex: np.ndarray, maps: np.ndarray, background: int, out=None) -> np.ndarray:
    return cv2.remap(
        tex,
        maps,
        None,
        cv2.INTER_LINEAR,
        dst=out,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=int(background),
    )


def _sample(
    tex: np.ndarray, uv: np.ndarray, background: int, ss: int, step: int, w: int, h: int, needed=None
) -> np.ndarray:
    """Texture sampled at every sub-sample and box-averaged to (h, w), uint8 (``supersample=ss``); tile
    by tile (:func:`_tiles`), only inside the disk ``needed`` (None: everywhere; elsewhere 0)."""
    tex_t = _transposed(tex) if _along_columns(uv) else None
    if tex_t is not None:  # same samples, read along the transposed texture's rows
        tex, uv = tex_t, np.ascontiguousarray(uv[..., ::-1])
    # the whole image's maps, sliced: per-tile maps (_TileMaps) would be resized with weights of
    # 1 / (ss step), which round differently with the tile's offset when ss step is not a power of 2
    maps = _subsample_map(uv, ss, step, w, h)
    img = np.zeros((h, w), np.uint8)
    for _, (y0, y1, x0, x1) in _tiles(w, h, needed):
        hi = _remap(tex, maps[ss * y0 : ss * y1, ss * x0 : ss * x1], background)
        if ss > 1:
            cv2.resize(hi, (x1 - x0, y1 - y0), dst=img[y0:y1, x0:x1], interpolation=cv2.INTER_AREA)
        else:
            img[y0:y1, x0:x1] = hi
    return img


# --------------------------------------------------------------------------------------------------
# mip-mapped sampling (opt-in: one sample per pixel from a texture level matched to the footprint)

MIP_TEXELS_PER_PX = 1.3
"""Texel density (texels per output pixel along the pixel's longer footprint axis) at which the
mip-mapped path switches level: a tile is sampled at the level ``round(log2(rho / 1.3))``, so at 0.92-1.84
texels per pixel for the tile's mean footprint ``rho`` (bilinear sampling denser than about 2 texels
per pixel aliases; sparser than 1 blurs; measured on the plate and chessboard renders of the tests)."""
_PYRAMIDS: list = []  # [(weakref to a read-only texture, background, [level 0, level 1, ...])], the last few


def _half(img: np.ndarray, background: int) -> np.ndarray:
    """The next mip level: pad right / bottom to an even size with ``background`` (what the renderer
    shows beyond the texture), then the exact 2 x 2 box mean (``INTER_AREA`` at factor 2). Texel ``j``
    of the result covers texels ``2j, 2j + 1``: level-``L`` coordinates are ``(u_0 + 0.5) / 2^L - 0.5``."""
    h, w = img.shape
    if h % 2 or w % 2:
        img = cv2.copyMakeBorder(img, 0, h % 2, 0, w % 2, cv2.BORDER_CONSTANT, value=int(background))
    out = cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)
    out.setflags(write=False)
    return out


def _pyramid(tex: np.ndarray, top: int, background: int) -> list:
    """Mip levels ``0 .. top`` of the texture (at least; do not modify the list): kept for read-only
    textures (the last four), built afresh for writeable ones (they could change between calls)."""
    if tex.flags.writeable:
        levels = [tex]
    else:
        for entry in _PYRAMIDS:
            ref, bg, levels = entry
            if ref() is tex and bg == background:
                break
        else:
            levels = [tex]
            _PYRAMIDS[:] = [(weakref.ref(tex), background, levels)] + _PYRAMIDS[:3]
    while len(levels) <= top:
        levels.append(_half(levels[-1], background))
    return levels


_MIP_STRIDE = 4  # the footprint is evaluated at every 4th lattice node (8 px apart at map_step_px 2)


@functools.lru_cache(maxsize=8)
def _sub_lattice_visible(w: int, h: int, step: int, fov_circle) -> np.ndarray:
    """The nodes of the mip sub-lattice (every ``_MIP_STRIDE``-th lattice node) inside the image and
    (within one sub-lattice spacing) the field of view, (my, mx) bool."""
    k = _MIP_STRIDE
    a, nx, ny = _lattice(w, h, step)
    px = a + k * step * np.arange(len(range(0, nx, k)))
    py = a + k * step * np.arange(len(range(0, ny, k)))
    inside = ((px >= 0) & (px <= w - 1))[None, :] & ((py >= 0) & (py <= h - 1))[:, None]
    if fov_circle is not None:
        (cx, cy), r0 = fov_circle
        inside = inside & (np.hypot(px[None, :] - cx, py[:, None] - cy) < r0 + step * k)
    inside.setflags(write=False)
    return inside


def _mip_lambda(uv: np.ndarray, step: int, w: int, h: int, fov_circle):
    """Mip level ``lambda = log2(rho / MIP_TEXELS_PER_PX)`` at a coarse sub-lattice (every
    ``_MIP_STRIDE``-th node), ``rho = max(|du/dx|, |du/dy|)`` texels per output pixel (central
    differences of the texture coordinates); nodes whose rays miss the plane get the median. Returns
    ``(lambda (my, mx) float32, the values that matter: inside the image and the field of view)``."""
    k = _MIP_STRIDE
    sub = np.ascontiguousarray(uv[::k, ::k])  # (a strided view makes every difference below 10x slower)
    my, mx = sub.shape[:2]
    hit = sub[..., 0] > _FAR / 2
    spacing = float(k * step)
    gx = np.zeros(sub.shape, float)
    gy = np.zeros(sub.shape, float)
    gx[:, 1:-1] = (sub[:, 2:] - sub[:, :-2]) / (2 * spacing)
    gx[:, 0], gx[:, -1] = (sub[:, 1] - sub[:, 0]) / spacing, (sub[:, -1] - sub[:, -2]) / spacing
    gy[1:-1] = (sub[2:] - sub[:-2]) / (2 * spacing)
    gy[0], gy[-1] = (sub[1] - sub[0]) / spacing, (sub[-1] - sub[-2]) / spacing
    ok = hit.copy()
    ok[:, 1:] &= hit[:, :-1]
    ok[:, :-1] &= hit[:, 1:]
    ok[1:] &= hit[:-1]
    ok[:-1] &= hit[1:]
    rho2 = np.maximum(gx[..., 0] ** 2 + gx[..., 1] ** 2, gy[..., 0] ** 2 + gy[..., 1] ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = 0.5 * np.log2(rho2) - math.log2(MIP_TEXELS_PER_PX)
    ok &= np.isfinite(lam)
    inside = ok & _sub_lattice_visible(w, h, step, fov_circle)
    if not ok.any():
        return np.zeros((my, mx), np.float32), np.zeros(0)
    if not ok.all():
        lam = np.where(ok, lam, float(np.median(lam[inside] if inside.any() else lam[ok])))
    lam = lam.astype(np.float32)
    return lam, lam[inside]


def _sample_mip(
    tex: np.ndarray,
    uv: np.ndarray,
    background: int,
    step: int,
    w: int,
    h: int,
    fov_circle=None,
    trilinear=False,
    needed=None,
) -> np.ndarray:
    """Texture sampled once per pixel, bilinearly, from the mip levels matched to the pixel footprint
    (module docstring, "Mip-mapped sampling"): one level per tile, or with ``trilinear`` each pixel a
    blend of levels ``floor(lambda)`` and ``floor(lambda) + 1`` (weights ``1 - |lambda - l|``), ``lambda``
    clipped to the range met in the visible field. Only the pixels inside the disk ``needed``
    (``((cx, cy), radius)`` px, or None: all) are sampled; the others are 0 (the field-of-view mask
    overwrites them).
    Returns the image, (h, w) uint8."""
    lam, vis = _mip_lambda(uv, step, w, h, fov_circle)
    lo, hi = (float(q) for q in np.percentile(vis, [0.5, 99.5])) if vis.size else (0.0, 0.0)
    Lmin = max(0, int(math.floor(lo)))
    Lmax = max(Lmin, int(math.ceil(hi)))
    lam = np.clip(lam, np.float32(Lmin), np.float32(Lmax))
    transpose = _along_columns(uv)
    maps = _TileMaps(uv, step, transpose)
    pyramid = _levels(tex, Lmin, Lmax, background, transpose)
    img = np.zeros((h, w), np.uint8)
    node, a = float(_MIP_STRIDE * step), -0.5 * (1 + step)  # sub-lattice node j sits at a + node * j

    def part(level, y0, y1, x0, x1, out=None):
        return _remap_level(pyramid[level], maps(level, y0, y1, x0, x1), background, transpose, out)

    def node_range(y0, y1, x0, x1):
        # lambda's range over a rectangle: that of the sub-lattice nodes around it (bilinear
        # interpolation stays within them)
        j0, j1 = int((y0 - a) // node), int((y1 - 1 - a) // node) + 2
        i0, i1 = int((x0 - a) // node), int((x1 - 1 - a) // node) + 2
        nodes = lam[j0:j1, i0:i1]
        return float(nodes.min()), float(nodes.max())

    def one_level(item):
        # the level nearest to the whole tile's footprint (0.7-1.4 x MIP_TEXELS_PER_PX texels per px
        # at its mean); blur steps between tiles leave edge lines (and so corners) where they are:
        # every level is a symmetric filter of the same texture
        tile, (y0, y1, x0, x1) = item
        level = 0 if Lmax == 0 else int(round(0.5 * sum(node_range(*tile))))
        part(level, y0, y1, x0, x1, img[y0:y1, x0:x1])

    if not trilinear or Lmax == 0:
        for item in _tiles(w, h, needed):
            one_level(item)
        return img
    full = _lambda_image(lam, step, w, h)

    def levels(first, last, y0, y1, x0, x1):
        # the rectangle sampled at levels first .. last; each level's maps from the finer one's
        m = maps(first, y0, y1, x0, x1)
        for level in range(first, last + 1):
            if level > first:
                m = cv2.addWeighted(m, 0.5, m, 0.0, -0.25)  # one level coarser: (u + 0.5) / 2 - 0.5
            yield _remap_level(pyramid[level], m, background, transpose)

    def blended(item):
        _, (y0, y1, x0, x1) = item
        lo_t, hi_t = node_range(y0, y1, x0, x1)
        l0 = int(math.floor(lo_t))
        l1 = min(Lmax, int(math.floor(hi_t)) + 1) if hi_t > l0 else l0
        lt, out = full[y0:y1, x0:x1], img[y0:y1, x0:x1]
        if l1 == l0:
            part(l0, y0, y1, x0, x1, out)
        elif l1 == l0 + 1:  # (1 - f) A + f B, f = lambda - l0 in [0, 1] here; rounded to 8 bits
            f = cv2.subtract(lt, float(l0))
            A, B = levels(l0, l1, y0, y1, x0, x1)
            cv2.blendLinear(A, B, cv2.subtract(1.0, f), f, dst=out)
        elif l1 == l0 + 2:  # the same twice: f = clip(lambda - l0, 0, 1), g = clip(lambda - l0 - 1, 0, 1)
            f = cv2.min(cv2.max(cv2.subtract(lt, float(l0)), 0.0), 1.0)
            g = cv2.min(cv2.max(cv2.subtract(lt, float(l0 + 1)), 0.0), 1.0)
            A, B, C = levels(l0, l1, y0, y1, x0, x1)
            AB = cv2.blendLinear(A, B, cv2.subtract(1.0, f), f)  # = B where lambda >= l0 + 1
            cv2.blendLinear(AB, C, cv2.subtract(1.0, g), g, dst=out)
        else:  # tent weights 1 - |lambda - l| over four or more levels
            acc = np.zeros(lt.shape, np.float32)
            for level, sample in enumerate(levels(l0, l1, y0, y1, x0, x1), start=l0):
                wgt = np.float32(1.0) - np.abs(lt - np.float32(level))
                np.maximum(wgt, np.float32(0.0), out=wgt)
                acc += cv2.multiply(sample, wgt, dtype=cv2.CV_32F)
            out[...] = cv2.add(acc, 0.0, dtype=cv2.CV_8U)

    for item in _tiles(w, h, needed):
        blended(item)
    return img


def _lambda_image(lam: np.ndarray, step: int, w: int, h: int) -> np.ndarray:
    """The sub-lattice's mip level ``lam`` (every ``_MIP_STRIDE``-th lattice node) bilinearly resized to
    every pixel, (h, w) float32."""
    k = _MIP_STRIDE
    my, mx = lam.shape
    crop = (k * step - 1) // 2 + (1 + step) // 2  # node j sits at -(1 + step) / 2 + k step j
    full = cv2.resize(lam, (mx * k * step, my * k * step), interpolation=cv2.INTER_LINEAR)
    return full[crop : crop + h, crop : crop + w]


def _levels(tex, lo: int, hi: int, background: int, transpose: bool) -> dict:
    """``{level: (image, its transpose or None)}`` for the mip levels ``lo .. hi`` (:func:`_pyramid`; the
    transpose if ``transpose`` and it can be cached), built once per frame."""
    chain = _pyramid(tex, hi, background)
    return {
        level: (chain[level], _transposed(chain[level]) if transpose else None) for level in range(lo, hi + 1)
    }


def _tiles(w: int, h: int, needed):
    """The ``_MIP_TILE`` tiles of a ``w x h`` image as ``(tile, rect)``, each ``(y0, y1, x0, x1)`` px
    (end exclusive), ``rect`` the bounding box of the tile's pixels inside the disk ``needed``
    (``((cx, cy), radius)``; None: the whole tile); tiles outside the disk are left out."""
    out = []
    for y0 in range(0, h, _MIP_TILE[1]):
        y1 = min(h, y0 + _MIP_TILE[1])
        for x0 in range(0, w, _MIP_TILE[0]):
            x1 = min(w, x0 + _MIP_TILE[0])
            rect = (y0, y1, x0, x1) if needed is None else _disk_box(y0, y1, x0, x1, needed)
            if rect is not None:
                out.append(((y0, y1, x0, x1), rect))
    return out


def _disk_box(y0: int, y1: int, x0: int, x1: int, disk):
    """Bounding box ``(y0, y1, x0, x1)`` of the pixels of ``[x0, x1) x [y0, y1)`` whose centres lie in
    ``disk`` (``((cx, cy), r)``), or None; the disk's extent is taken at the row (column) of the
    rectangle nearest its centre."""
    (cx, cy), r = disk
    dy = max(y0 - cy, 0.0, cy - (y1 - 1))
    dx = max(x0 - cx, 0.0, cx - (x1 - 1))
    if dx * dx + dy * dy >= r * r:
        return None
    hw, hh = math.sqrt(r * r - dy * dy), math.sqrt(r * r - dx * dx)
    bx0, bx1 = max(x0, math.floor(cx - hw)), min(x1, math.ceil(cx + hw) + 1)
    by0, by1 = max(y0, math.floor(cy - hh)), min(y1, math.ceil(cy + hh) + 1)
    if bx0 >= bx1 or by0 >= by1:
        return None
    return by0, by1, bx0, bx1


_MIP_MODES = ("mip", "trilinear")
_MIP_TILE = (256, 144)  # (w, h) px: each tile is remapped at its own level (two with trilinear)


class _TileMaps:
    """``cv2.remap`` maps of one rectangle of the image at one mip level, interpolated from the lattice's
    texture coordinates as :func:`_subsample_map` does for the whole image (``supersample=1``), but
    only over the rectangle and in level-``L`` texels, ``(u_0 + 0.5) / 2^L - 0.5``.

    ``cv2.resize`` of lattice nodes ``n0 .. n1 - 1`` by ``step`` puts output pixel ``X`` (whole-image
    index ``X + step``) at node ``(X + 0.5) / step + 0.5``, which is inside the block (no border
    clamping) for ``n0 = floor((X0 + 0.5) / step + 0.5)`` and ``n1 = ceil((X1 - 0.5) / step + 0.5) + 1``.
    Nodes next to a miss stay far outside (background), as in :func:`_subsample_map`."""

    def __init__(self, uv: np.ndarray, step: int, transpose: bool):
        lat = uv[..., ::-1] if transpose else uv
        self.lat = np.ascontiguousarray(lat, dtype=np.float32)
        miss = (uv[..., 0] <= _FAR / 2).astype(np.uint8)
        self.far = cv2.dilate(miss, np.ones((3, 3), np.uint8)) if miss.any() else None
        self.step = step

    def _nodes(self, x0: int, x1: int) -> tuple[int, int]:
        s = self.step
        return math.floor((x0 + 0.5) / s + 0.5), math.ceil((x1 - 0.5) / s + 0.5) + 1

    def __call__(self, level: int, y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
        s = self.step
        (j0, j1), (i0, i1) = self._nodes(y0, y1), self._nodes(x0, x1)
        sub = self.lat[j0:j1, i0:i1]
        if level:
            k = 0.5**level
            sub = cv2.addWeighted(sub, k, sub, 0.0, 0.5 * k - 0.5)
        size = ((i1 - i0) * s, (j1 - j0) * s)
        oy, ox = y0 + s - j0 * s, x0 + s - i0 * s
        if s == 1:
            maps = np.ascontiguousarray(sub[oy : oy + y1 - y0, ox : ox + x1 - x0])
        else:
            maps = cv2.resize(sub, size, interpolation=cv2.INTER_LINEAR)[oy : oy + y1 - y0, ox : ox + x1 - x0]
        if self.far is not None:
            far = self.far[j0:j1, i0:i1]
            if far.any():
                maps = np.array(maps)
                near = cv2.resize(far, size, interpolation=cv2.INTER_NEAREST)
                maps[near[oy : oy + y1 - y0, ox : ox + x1 - x0] > 0] = _FAR
        return maps


def _remap_level(level, maps: np.ndarray, background: int, transpose: bool, out=None) -> np.ndarray:
    """``cv2.remap`` of a mip level ``(image, its transpose or None)`` (:func:`_levels`) at its texture
    coordinates ``maps`` (swapped if ``transpose``), into ``out`` (uint8, the maps' shape) if given."""
    lev, lev_t = level
    if transpose:
        if lev_t is None:
            maps = np.ascontiguousarray(maps[..., ::-1])
        else:
            lev = lev_t
    return _remap(lev, maps, background, out)


# --------------------------------------------------------------------------------------------------
# photometry


@functools.lru_cache(maxsize=8)
def _radius_map(w: int, h: int, cx: float, cy: float) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r = np.hypot(xx - np.float32(cx), yy - np.float32(cy))
    r.setflags(write=False)
    return r


@functools.lru_cache(maxsize=8)
def _fov_alpha(w: int, h: int, cx: float, cy: float, radius: float, soft: float) -> np.ndarray:
    alpha = np.clip(0.5 - (_radius_map(w, h, cx, cy) - np.float32(radius)) / np.float32(soft), 0.0, 1.0)
    alpha = alpha.astype(np.float32)
    alpha.setflags(write=False)
    return alpha


_PHOTO_STEP = 8
"""Lattice spacing (px) of the illumination: ``cos(i) / d^2 * cos^4(alpha) * V_rim`` is smooth (its
relative second derivative is about ``7 / f^2`` for a fronto-parallel board), so bilinear
interpolation from nodes 8 px apart is within ``8^2 / 8 * 7 / f^2``, below 1e-3 of the signal (0.2 DN
at white) for the focal lengths here (f >= 600 px)."""


def _illumination_lattice(d: np.ndarray, T: np.ndarray, lighting: Lighting) -> np.ndarray:
    """``cos(i) / d^2 * cos^4(alpha)`` (1/mm^2, or 1 per term switched off) at the lattice nodes (ny, nx)."""
    n = T[:3, 2]
    c = float(n @ T[:3, 3])  # signed distance of the plane from the camera centre (mm)
    flat = d.reshape(-1, 3)
    norm2 = np.einsum("ij,ij->i", flat, flat)
    E = np.ones(len(flat))
    with np.errstate(divide="ignore", invalid="ignore"):
        if lighting.point_light:
            dn = flat @ n
            E = np.where(dn * c > 0, np.abs(dn) ** 3 / (c * c * norm2 * np.sqrt(norm2)), 0.0)
        if lighting.natural_vignetting:
            cos2 = flat[:, 2] ** 2 / norm2
            E = E * cos2 * cos2
    return np.nan_to_num(E, nan=0.0, posinf=0.0).reshape(d.shape[:2])


@functools.lru_cache(maxsize=8)
def _metering_mask(w: int, h: int, step: int, fov_circle) -> np.ndarray:
    """Lattice nodes inside the image and the field of view: where exposure is metered."""
    pix = _lattice_pixels(w, h, step)
    inside = (pix[..., 0] >= 0) & (pix[..., 0] <= w - 1) & (pix[..., 1] >= 0) & (pix[..., 1] <= h - 1)
    if fov_circle is not None:
        (cx, cy), r0 = fov_circle
        inside &= np.hypot(pix[..., 0] - cx, pix[..., 1] - cy) < r0
    inside.setflags(write=False)
    return inside


def _illumination(d, T, lighting: Lighting, step: int, w: int, h: int, fov_circle) -> np.ndarray:
    """Illumination (h, w), float32, scaled by the exposure so that white reaches ``white_dn / 255``;
    computed at the lattice nodes ``d`` (spacing ``step``, :data:`_PHOTO_STEP`) and resized bilinearly."""
    E = _illumination_lattice(d, T, lighting)
    if lighting.rim_coeffs:
        if fov_circle is not None:
            (cx, cy), r0 = fov_circle
        else:
            cx, cy, r0 = (w - 1) / 2, (h - 1) / 2, math.hypot(w, h) / 2
        pix = _lattice_pixels(w, h, step)
        rho2 = ((pix[..., 0] - cx) ** 2 + (pix[..., 1] - cy) ** 2) / float(r0) ** 2
        V = 1.0 + sum(a * rho2**k for k, a in enumerate(lighting.rim_coeffs, start=1))
        if V[_metering_mask(w, h, step, None)].min() <= 0:
            raise InputError(
                f"rim_coeffs {lighting.rim_coeffs} make the rim vignetting <= 0 inside the image"
            )
        E = E * V
    if lighting.exposure_distance_mm is not None:
        ref = 1.0 / lighting.exposure_distance_mm**2 if lighting.point_light else 1.0
    else:
        sample = E[_metering_mask(w, h, step, fov_circle)]
        sample = sample[sample > 0]
        ref = float(np.percentile(sample, lighting.metering_percentile)) if sample.size else 1.0
    return _upsample(E * (lighting.white_dn / 255.0 / ref), 1, step, w, h)


@functools.lru_cache(maxsize=1)
def _normal_table() -> np.ndarray:
    """The 65536 quantiles ``Phi^-1((k + 0.5) / 65536)`` of the standard normal, float32, rescaled to unit
    variance (the table stops at +-4.3 sigma: a grey level off by more than 4.3 sigma has probability
    1.7e-5 in the exact Gaussian and none here)."""
    from scipy.special import ndtri

    z = ndtri((np.arange(65536) + 0.5) / 65536.0)
    z /= np.sqrt(np.mean(z * z))
    z = z.astype(np.float32)
    z.setflags(write=False)
    return z


def _standard_normal(rng: np.random.Generator, shape) -> np.ndarray:
    """Standard normal draws, float32: a uniform 16-bit index into :func:`_normal_table` (inverse-CDF
    sampling at 2^16 levels; 3-4 x faster than ``rng.standard_normal``, which took 9 of a frame's
    20 ms). Exact in distribution to 1 / 65536 in probability, within +-4.3 sigma."""
    return np.take(_normal_table(), rng.integers(0, 65536, size=shape, dtype=np.uint16))


def _noise(img, noise_sigma_dn, gain_e_per_dn, rng) -> np.ndarray:
    """``img`` (float32, modified in place) plus shot and read noise."""
    sigma = check_positive(noise_sigma_dn, "noise_sigma_dn", allow_zero=True)
    if gain_e_per_dn is not None:
        gain = check_positive(gain_e_per_dn, "gain_e_per_dn")
        if rng is None:
            raise InputError("gain_e_per_dn (shot noise) needs rng=numpy.random.default_rng(seed)")
        shot = np.sqrt(np.maximum(img, 0.0) / np.float32(gain))
        img += shot * _standard_normal(check_rng(rng), img.shape)
    if sigma > 0:
        if rng is None:
            raise InputError("noise_sigma_dn > 0 needs rng=numpy.random.default_rng(seed)")
        img = cv2.scaleAdd(_standard_normal(check_rng(rng), img.shape), float(sigma), img)
    return img


def _jpeg(img: np.ndarray, quality) -> np.ndarray:
    if quality is None:
        return img
    if (
        isinstance(quality, bool)
        or not isinstance(quality, (int, np.integer))
        or not 1 <= int(quality) <= 100
    ):
        raise InputError(f"jpeg_quality must be an integer 1..100 or None; got {quality!r}")
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    return cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)


@functools.lru_cache(maxsize=8)
def _fov_weights(w: int, h: int, cx: float, cy: float, radius: float, soft: float, border: float):
    """``(alpha, border * (1 - alpha))`` of the field-of-view mask, float32 (h, w): the camera-only part
    of the photometry, cached."""
    alpha = _fov_alpha(w, h, cx, cy, radius, soft)
    beta = (np.float32(border) * (np.float32(1.0) - alpha)).astype(np.float32)
    beta.setflags(write=False)
    return alpha, beta


def _check_fov(fov_circle, fov_soft_px):
    """``(((cx, cy), radius), soft)`` as floats (px), or ``(None, None)`` without a field of view."""
    if fov_circle is None:
        return None, None
    try:
        (cx, cy), radius = fov_circle
        cx, cy = float(cx), float(cy)
    except (TypeError, ValueError):
        raise InputError(f"fov_circle must be ((cx, cy), radius) in px; got {fov_circle!r}") from None
    r = check_positive(radius, "fov_circle radius")
    return ((cx, cy), r), check_positive(fov_soft_px, "fov_soft_px")


def _photometry(
    img, fov_circle, fov_soft_px, border, blur_sigma_px, noise_sigma_dn, gain_e_per_dn, rng, jpeg_quality
) -> np.ndarray:
    """Field of view (checked by :func:`_check_fov`), blur, noise, 8 bits, JPEG; ``img`` (float32) is
    modified in place."""
    if fov_circle is not None:
        (cx, cy), r = fov_circle
        h, w = img.shape
        alpha, beta = _fov_weights(w, h, cx, cy, r, fov_soft_px, float(border))
        np.multiply(img, alpha, out=img)
        if border:  # beta = border (1 - alpha) is 0 for a black border
            np.add(img, beta, out=img)
    sigma = check_positive(blur_sigma_px, "blur_sigma_px", allow_zero=True)
    if sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    img = _noise(img, noise_sigma_dn, gain_e_per_dn, rng)
    # round half to even and saturate to 0..255, as np.clip(np.rint(img), 0, 255) (one pass)
    out = cv2.add(img, _zeros(img.shape), dtype=cv2.CV_8U)
    return _jpeg(out, jpeg_quality)


@functools.lru_cache(maxsize=4)
def _zeros(shape) -> np.ndarray:
    z = np.zeros(shape, np.float32)
    z.setflags(write=False)
    return z


# --------------------------------------------------------------------------------------------------
# public renderers


@dataclass(frozen=True)
class _Frame:
    """The checked, pose-dependent quantities of one render."""

    T: np.ndarray
    G: np.ndarray
    back: bool
    d: np.ndarray = field(repr=False)


@functools.lru_cache(maxsize=16)
def _camera_rays(camera: CameraModel) -> RayModel:
    """``RayModel.of_camera``, kept per camera (building one validates a camera: about 1 ms)."""
    return RayModel.of_camera(camera)


def _frame(camera, rays, T_cam_grid, T_tex, tex_shape, step) -> tuple[_Frame, object]:
    T = _check_T(T_cam_grid)
    if rays is None:
        rays = _camera_rays(camera)
    elif isinstance(rays, RayModel):
        if rays.image_size != camera.image_size:
            raise InputError(f"rays is for {rays.image_size} px images but camera for {camera.image_size}")
    elif not callable(rays):
        raise InputError(f"rays must be a RayModel or a function pixels (N, 2) -> rays (N, 3); got {rays!r}")
    _check_in_front(T, T_tex, tex_shape)
    G = T_tex @ _plane_homography(T)
    back = bool((T[:3, :3].T @ -T[:3, 3])[2] > 0)  # camera centre on the grid's +z side: the back
    w, h = camera.image_size
    return _Frame(T, G, back, _lattice_directions(rays, w, h, step)), rays


def render_plane(
    texture_img,
    px_per_mm: float,
    camera: CameraModel,
    T_cam_grid,
    *,
    supersample: int | str = 3,
    background: int = 0,
    T_texture_grid=None,
    map_step_px: int = 2,
    fov_circle=None,
    fov_soft_px: float = 1.5,
    border_value: int = 0,
    blur_sigma_px: float = 0.0,
    noise_sigma_dn: float = 0.0,
    rng: np.random.Generator | None = None,
    rays=None,
    lighting: Lighting | None = None,
    gain_e_per_dn: float | None = None,
    jpeg_quality: int | None = None,
    back_value: int | None = 128,
) -> np.ndarray:
    """Render a planar texture lying on ``z = 0`` of the ``grid`` frame as seen by ``camera``.

    Parameters
    ----------
    texture_img : numpy.ndarray, shape (Ht, Wt), uint8
        Pattern texture (e.g. from ``pattern.texture(px_per_mm)``); at most 32767 px per side.
    px_per_mm : float
        Texture resolution; used with the grid origin at the texture's top-left corner when
        ``T_texture_grid`` is not given.
    camera : endolab.camera.CameraModel
        Intrinsics, distortion, image size ``(w, h)`` (and optional image rotation).
    T_cam_grid : array_like, shape (4, 4)
        Pose of the pattern: ``p_cam = T_cam_grid @ p_grid`` (mm).
    supersample : int, "mip" or "trilinear"
        Sub-samples per output pixel along each axis (>= 1; box-averaged), or one bilinear sample per
        pixel from the mip-map level of the texture matched to the pixel footprint, chosen per tile
        (``"mip"``) or blended per pixel (``"trilinear"``); see the module docstring, "Mip-mapped
        sampling", for their speed and accuracy.
    background : int
        Grey value (0..255) where rays miss the plane or the texture.
    T_texture_grid : array_like, shape (3, 3), optional
        Map from grid mm ``(x, y, 1)`` to texture pixels ``(u, v, 1)`` (``pattern.texture`` returns
        it); overrides ``px_per_mm``.
    map_step_px : int
        Spacing of the exactly computed rays, output px (1 = every pixel); see the module docstring.
    fov_circle : tuple, optional
        ``((cx, cy), radius)`` px of a circular field of view; outside it the image is ``border_value``
        (the scope's dark border), with a linear edge ramp ``fov_soft_px`` wide.
    fov_soft_px : float
        Width of the field-of-view edge ramp, px.
    border_value : int
        Grey value outside the field of view (0..255).
    blur_sigma_px : float
        Gaussian blur applied after sampling (0 = none), px.
    noise_sigma_dn : float
        Standard deviation of additive Gaussian (read) noise, grey levels; needs ``rng``.
    rng : numpy.random.Generator, optional
        Source of the noise (required when there is noise).
    rays : RayModel or callable, optional
        The pixels' viewing rays instead of ``camera``'s: a :class:`~endolab.sim.rays.RayModel`
        (cached, fast; ``RayModel.oblique(scope, theta)`` is exact for a tilted oblique scope) or any
        function ``pixels (N, 2) px -> directions (N, 3)`` in the camera frame (NaN: no ray; evaluated
        on the lattice at every call). ``camera`` still gives the image size and ``K`` for defaults.
    lighting : Lighting, optional
        Point light, vignetting and exposure (module docstring); None: the flat texture.
    gain_e_per_dn : float, optional
        Conversion gain (electrons per grey level) for signal-dependent shot noise; None: none.
    jpeg_quality : int, optional
        JPEG-compress the result at this quality (1-100); None: no compression.
    back_value : int or None
        Grey value of the board's back, seen when the camera is on the grid's ``+z`` side; None
        raises instead.

    Returns
    -------
    numpy.ndarray, shape (h, w), uint8

    Raises
    ------
    InputError
        Bad arguments; the board behind the camera; the board seen from behind with ``back_value=None``.
    """
    tex = _check_texture(texture_img)
    if not isinstance(camera, CameraModel):
        raise InputError(f"camera must be an endolab.camera.CameraModel; got {type(camera).__name__}")
    mip = supersample if isinstance(supersample, str) else None
    if mip is not None and mip not in _MIP_MODES:
        raise InputError(f"supersample must be an integer >= 1, 'mip' or 'trilinear'; got {supersample!r}")
    ss = None if mip else _int_at_least(supersample, "supersample", 1)
    step = _int_at_least(map_step_px, "map_step_px", 1)
    background, border_value = _grey(background, "background"), _grey(border_value, "border_value")
    if lighting is not None and not isinstance(lighting, Lighting):
        raise InputError(
            f"lighting must be an endolab.sim.render.Lighting or None; got {type(lighting).__name__}"
        )
    if T_texture_grid is None:
        ppm = check_positive(px_per_mm, "px_per_mm")
        T_tex = np.array([[ppm, 0, -0.5], [0, ppm, -0.5], [0, 0, 1.0]])
    else:
        T_tex = as_float_array(T_texture_grid, "T_texture_grid", (3, 3))
    fov_circle, fov_soft = _check_fov(fov_circle, fov_soft_px)
    fr, rays = _frame(camera, rays, T_cam_grid, T_tex, tex.shape, step)
    if fr.back:
        if back_value is None:
            raise InputError(
                "the board is seen from behind (camera on the grid's +z side) and back_value=None"
            )
        tex = _uniform(tex.shape, _grey(back_value, "back_value"))
    w, h = camera.image_size
    uv = _texture_lattice(fr.d, fr.G)
    # the field-of-view mask is 0 from radius + soft / 2 on: nothing beyond needs sampling
    needed = None if fov_circle is None else (fov_circle[0], fov_circle[1] + 0.5 * fov_soft + 1.0)
    if ss is None:
        img = _sample_mip(tex, uv, background, step, w, h, fov_circle, mip == "trilinear", needed)
    else:
        img = _sample(tex, uv, background, ss, step, w, h, needed)
    if lighting is not None:  # the reflectance (uint8) times the illumination, float32
        d = _lattice_directions(rays, w, h, _PHOTO_STEP) if step != _PHOTO_STEP else fr.d
        E = _illumination(d, fr.T, lighting, _PHOTO_STEP, w, h, fov_circle)
        img = cv2.multiply(img, E, dtype=cv2.CV_32F)
    else:
        img = img.astype(np.float32)
    return _photometry(
        img,
        fov_circle,
        fov_soft,
        float(border_value),
        blur_sigma_px,
        noise_sigma_dn,
        gain_e_per_dn,
        rng,
        jpeg_quality,
    )


def texture_px_per_mm(
    pattern_size_mm, camera: CameraModel, T_cam_grid, *, texels_per_px: float = 1.5, max_side_px: int = 12000
) -> float:
    """A texture resolution fine enough for :func:`render_plane`: ``texels_per_px`` texels per output
    pixel where the pattern is seen largest (at its nearest corner or centre), rounded to 0.1 px/mm.

    Bilinear sampling of the exact, area-averaged texture keeps every edge where it is (the
    interpolation kernel is symmetric), so a coarser texture only softens edges by about one texel;
    1.5 texels per pixel keeps that well below the supersampling's own footprint.

    Parameters
    ----------
    pattern_size_mm : tuple of float
        ``(width, height)`` of the texture, mm (``pattern.size_mm``).
    camera : CameraModel
    T_cam_grid : array_like, shape (4, 4)
    texels_per_px : float
    max_side_px : int
        Cap on the texture's longer side, px.

    Returns
    -------
    float
        px per mm.
    """
    T = _check_T(T_cam_grid)
    k = check_positive(texels_per_px, "texels_per_px")
    w_mm, h_mm = (float(v) for v in pattern_size_mm)
    f = max(float(camera.K[0, 0]), float(camera.K[1, 1]))
    pts = np.array([[0, 0, 0], [w_mm, 0, 0], [0, h_mm, 0], [w_mm, h_mm, 0], [w_mm / 2, h_mm / 2, 0]], float)
    z = (pts @ T[:3, :3].T + T[:3, 3])[:, 2]
    z_min = float(np.min(z[z > 0])) if np.any(z > 0) else float(np.linalg.norm(T[:3, 3]))
    ppm = k * f / max(z_min, 1e-6)
    return float(max(0.1, round(min(ppm, max_side_px / max(w_mm, h_mm)), 1)))


@functools.lru_cache(maxsize=4)
def _cached_texture(pattern, px_per_mm: float):
    tex, T_tex = pattern.texture(px_per_mm)
    tex = np.array(tex, dtype=np.uint8)
    tex.setflags(write=False)  # read-only: render_plane may keep its transpose
    return tex, T_tex


def render_pattern(
    pattern,
    camera: CameraModel,
    T_cam_grid,
    *,
    px_per_mm: float | None = None,
    preset: str | None = None,
    conditions: str | Conditions | None = None,
    **options,
) -> np.ndarray:
    """Render ``pattern`` (any endolab pattern) through ``camera`` at pose ``T_cam_grid``.

    Parameters
    ----------
    pattern : endolab.patterns pattern
        Anything hashable with ``texture(px_per_mm) -> (image, T_texture_grid)`` and ``size_mm``
        (also :class:`endolab.sim.phantoms.TubePhantom`); the last few textures are cached.
    camera : CameraModel
    T_cam_grid : array_like, shape (4, 4)
    px_per_mm : float, optional
        Texture resolution; :func:`texture_px_per_mm` by default.
    preset : str, optional
        A key of :data:`PRESETS`: its lighting, field of view (centred on ``camera``'s, or ``rays``',
        imaged optical axis) and degradations become defaults; ``camera`` must have its frame size.
    conditions : str or Conditions, optional
        With ``preset``: the degradations (a key of :data:`CONDITIONS`); default the preset's.
    **options
        Passed to :func:`render_plane` (``supersample``, ``background``, ``fov_circle``, ``rays``,
        ``lighting``, ``rng``, ...); they override the preset's.

    Returns
    -------
    numpy.ndarray, shape (h, w), uint8
    """
    if preset is not None:
        p = get_preset(preset)
        if getattr(camera, "image_size", None) != p.image_size:
            raise InputError(
                f"preset {preset!r} is for {p.image_size[0]} x {p.image_size[1]} px frames; camera has "
                f"{getattr(camera, 'image_size', None)}: use PRESETS[{preset!r}].camera or a camera of "
                "that size"
            )
        ray_src = options.get("rays")
        options = {**p.options(conditions, ray_src if isinstance(ray_src, RayModel) else camera), **options}
    elif conditions is not None:
        options = {**_conditions(conditions).options(), **options}
    if px_per_mm is None:
        px_per_mm = texture_px_per_mm(pattern.size_mm, camera, T_cam_grid)
    tex, T_tex = _cached_texture(pattern, float(px_per_mm))
    return render_plane(tex, px_per_mm, camera, T_cam_grid, T_texture_grid=T_tex, **options)
