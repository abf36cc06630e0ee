"""Camera models: pinhole matrix, lens distortion and the oblique-scope image rotation.

Pipeline and frames
-------------------
A point ``p_cam`` (mm) in the camera frame (x right, y down, z along the optical axis, OpenCV's
convention) reaches a pixel (px, origin at the centre of the top-left pixel, x right, y down) in four
steps::

    x_u = (X/Z, Y/Z)                       undistorted normalised coordinates (dimensionless)
    x_d = distort(x_u)                     distorted normalised coordinates   (model-dependent)
    u_k = K (x_d, 1)                       pixel before the image rotation     (paper 000, Eq. 3)
    u   = R_theta,O u_k                    pixel after the oblique-scope rotation
                                           (paper 000, "Updating the camera matrix", Eq. 5)

so ``u = R_theta,O K (x_d, y_d, 1)^T``. ``R_theta,O K`` is not an upper-triangular pinhole matrix, and
``cv2.projectPoints`` reads only ``fx, fy, cx, cy`` from its camera matrix (it ignores both skew and
the lower-left entry), so it silently drops the rotation's off-diagonal terms. endolab therefore
projects with its own vectorised numpy code; :meth:`CameraModel.projection_matrix` returns ``R K``.

Distortion models (``CameraModel.model``)
-----------------------------------------
``"radtan"``
    OpenCV's radial-tangential model, coefficients ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])`` exactly
    in OpenCV's order (0, 4, 5 or 8 of them; 8 is OpenCV's rational model)::

        r2 = x^2 + y^2,  g = (1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + k5 r2^2 + k6 r2^3)
        x_d = x g + 2 p1 x y + p2 (r2 + 2 x^2)
        y_d = y g + p1 (r2 + 2 y^2) + 2 p2 x y

    OpenCV's thin-prism (12 coefficients) and tilted-sensor (14) terms are rejected.
``"kannala_brandt"``
    ``cv2.fisheye``: ``theta = atan(r_u)``, ``theta_d = theta (1 + k1 th^2 + k2 th^4 + k3 th^6 +
    k4 th^8)``, ``x_d = (theta_d / r_u) x_u``; coefficients ``(k1, k2, k3, k4)``.
``"division1"``, ``"division2"``
    The division models of single-image calibration (``specs/single_image_calibration.md``
    sections 1.1 and 1.5; Fitzgibbon 2001; two-parameter form after Santana-Cedres et al. 2015).
    The distortion centre is the principal point, the radius is measured on the *distorted* point,
    and the model maps distorted to undistorted coordinates::

        x_u = x_d / (1 + k1 r_d^2 [+ k2 r_d^4]),   r_d = |x_d|,   x_d = K^-1 u   (normalised)

    Coefficients ``(kappa,)`` or ``(k1, k2)``, dimensionless. With square pixels and no skew
    (``fx == fy == f``) this is exactly the spec's pixel form ``x_u = x~ / (1 + xi r^2)``,
    ``x~ = u - c``, ``r = |x~|`` in px, with ``kappa = xi f^2`` (spec 1.1). With ``fx != fy`` the
    radius is measured in normalised coordinates (the spec assumes square pixels and does not cover
    this case). Unprojection is closed form. Projection inverts the mapping: for division1 the
    quadratic ``kappa r_u r_d^2 - r_d + r_u = 0`` has the physical root (the one that tends to
    ``r_u`` as ``kappa -> 0``) ``x_d = 2 x_u / (1 + sqrt(1 - 4 kappa |x_u|^2))`` (spec 1.1); for
    division2 a bracketed Newton iteration solves ``r_u = r_d / (1 + k1 r_d^2 + k2 r_d^4)`` (spec 1.5).

Validity region
---------------
Every model above is a bijection only on a disc around the principal point: up to the first radius
where the radial profile folds back (its derivative vanishes), the distortion denominator vanishes
(the model's horizon) or, for Kannala-Brandt, ``theta = 90 deg``. :attr:`CameraModel.max_radius_undistorted`
and :attr:`CameraModel.max_radius_distorted` give that disc in normalised coordinates. Points outside
it raise :class:`~endolab.errors.InputError` (``outside="nan"`` returns NaN rows instead), so a lens
model is never evaluated on its non-physical, folded branch. For ``radtan`` the disc is computed from
the radial terms; the tangential terms are assumed small.

The distortion maps, their inverses and the validity radii are computed in :mod:`endolab.distortion`.

Conventions: lengths in mm, angles in rad, image coordinates in px; ``T_dst_src`` as in DESIGN.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from numbers import Integral, Real
from typing import Iterable, cast

import numpy as np
from numpy.typing import ArrayLike

from ._validate import as_float_array, check_same_length
from .distortion import TOL, distort, undistort, validity_radii
from .errors import ConvergenceError, InputError

__all__ = [
    "MODELS",
    "ImageRotation",
    "CameraModel",
    "project_points",
    "project_grid",
    "distort_normalized",
    "undistort_normalized",
    "undistort_points",
    "unproject",
    "reprojection_residuals",
    "reprojection_rms",
]

MODELS = ("radtan", "kannala_brandt", "division1", "division2")
"""Names accepted by :attr:`CameraModel.model`."""

_DIST_LENGTHS = {"radtan": (0, 4, 5, 8), "kannala_brandt": (4,), "division1": (1,), "division2": (2,)}
_DIST_NAMES = {
    "radtan": "(k1, k2, p1, p2[, k3[, k4, k5, k6]]) in OpenCV's order, or none",
    "kannala_brandt": "(k1, k2, k3, k4) as cv2.fisheye",
    "division1": "(kappa,)",
    "division2": "(k1, k2)",
}
_FORMAT = "endolab.CameraModel/1"


# ----------------------------------------------------------------------------------------------------
# Image rotation (oblique-viewing scopes)
# ----------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ImageRotation:
    """A rotation of the image plane about a centre, applied after ``K`` (paper 000, Eq. 3-5).

    Sign convention: ``theta_rad > 0`` is the rotation whose homogeneous matrix is the paper's
    ``R+_theta,O`` ("counter-clockwise", unnumbered equation after Eq. 4)::

        [[cos t, -sin t, (1 - cos t) Ox + sin t Oy],
         [sin t,  cos t, -sin t Ox + (1 - cos t) Oy],
         [0,      0,     1                        ]]

    applied to pixel coordinates (x right, **y down**). It turns the +x pixel axis towards +y, so on a
    normally displayed image (origin top-left) a positive ``theta_rad`` looks **clockwise** to the
    viewer; it is counter-clockwise only in a y-up plot of the same numbers. Physically, with ``O`` at
    the principal point, ``fx == fy`` and radially symmetric distortion, it is the image of the scene
    rotated by ``+theta`` right-handedly about the camera's +z (optical) axis. This keeps the paper's
    matrices literal (so its formulas and angles transfer unchanged) and agrees with endolab's
    right-handed frames. Use :meth:`counterclockwise` / :meth:`clockwise` to build the paper's
    ``R+`` / ``R-`` (Eq. 5) from a rotation magnitude.

    Parameters
    ----------
    theta_rad : float
        Rotation angle, rad (sign convention above).
    centre_px : array_like, shape (2,)
        Rotation centre ``O_IMG = (Ox, Oy)`` in px (paper 000, Eq. 2).
    """

    theta_rad: float
    centre_px: tuple[float, float]

    def __post_init__(self) -> None:
        if isinstance(self.theta_rad, bool) or not isinstance(self.theta_rad, Real):
            raise InputError(f"theta_rad must be a real number (rad); got {self.theta_rad!r}")
        if not math.isfinite(float(self.theta_rad)):
            raise InputError(f"theta_rad must be finite; got {self.theta_rad!r}")
        centre = as_float_array(self.centre_px, "centre_px", (2,))
        object.__setattr__(self, "theta_rad", float(self.theta_rad))
        object.__setattr__(self, "centre_px", (float(centre[0]), float(centre[1])))

    @classmethod
    def counterclockwise(cls, theta_rad: float, centre_px: ArrayLike) -> ImageRotation:
        """The paper's ``R+_theta,O`` (paper 000, equation after Eq. 4): ``ImageRotation(+theta, O)``.

        Parameters
        ----------
        theta_rad : float
            Rotation magnitude, rad (the paper's theta, normally >= 0).
        centre_px : array_like, shape (2,)
            Rotation centre ``O_IMG``, px.

        Returns
        -------
        ImageRotation
        """
        return cls(theta_rad, cast("tuple[float, float]", centre_px))  # __post_init__ converts it

    @classmethod
    def clockwise(cls, theta_rad: float, centre_px: ArrayLike) -> ImageRotation:
        """The paper's ``R-_theta,O`` (paper 000, Eq. 5): ``ImageRotation(-theta, O)``.

        Parameters
        ----------
        theta_rad : float
            Rotation magnitude, rad (the paper's theta, normally >= 0).
        centre_px : array_like, shape (2,)
            Rotation centre ``O_IMG``, px.

        Returns
        -------
        ImageRotation
        """
        if isinstance(theta_rad, bool) or not isinstance(theta_rad, Real):
            raise InputError(f"theta_rad must be a real number (rad); got {theta_rad!r}")
        return cls(-float(theta_rad), cast("tuple[float, float]", centre_px))  # __post_init__ converts it

    def matrix(self) -> np.ndarray:
        """Homogeneous 3x3 matrix acting on pixels ``(x, y, 1)``, px -> px (paper 000, Eq. 5 form).

        Returns
        -------
        numpy.ndarray, shape (3, 3)
        """
        c, s = math.cos(self.theta_rad), math.sin(self.theta_rad)
        ox, oy = self.centre_px
        return np.array([[c, -s, (1.0 - c) * ox + s * oy], [s, c, -s * ox + (1.0 - c) * oy], [0.0, 0.0, 1.0]])

    def inverse(self) -> ImageRotation:
        """The rotation by ``-theta_rad`` about the same centre.

        Returns
        -------
        ImageRotation
        """
        return ImageRotation(-self.theta_rad, self.centre_px)

    def apply(self, pixels: ArrayLike) -> np.ndarray:
        """Rotate pixel coordinates about the centre.

        Parameters
        ----------
        pixels : array_like, shape (N, 2)
            Pixel coordinates, px.

        Returns
        -------
        numpy.ndarray, shape (N, 2)
            Rotated pixel coordinates, px.
        """
        pix = as_float_array(pixels, "pixels", (None, 2))
        return _rotate(pix, self.theta_rad, self.centre_px)

    def to_dict(self) -> dict:
        """JSON-serialisable form: ``{"theta_rad": float, "centre_px": [Ox, Oy]}``."""
        return {"theta_rad": self.theta_rad, "centre_px": list(self.centre_px)}


def _rotate(pix: np.ndarray, theta: float, centre: tuple[float, float]) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    dx, dy = pix[:, 0] - centre[0], pix[:, 1] - centre[1]
    return np.column_stack((centre[0] + c * dx - s * dy, centre[1] + s * dx + c * dy))


# ----------------------------------------------------------------------------------------------------
# Camera model
# ----------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False, repr=False)
class CameraModel:
    """Intrinsics of a camera: pinhole matrix, distortion model and optional image rotation.

    The model and every symbol are defined in the module docstring: ``u = R_theta,O K (x_d, 1)``
    with ``x_d = distort(x_u)`` (paper 000, Eq. 3).

    Parameters
    ----------
    K : array_like, shape (3, 3)
        Pinhole matrix ``[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]``, px. ``fx, fy > 0``. Pass an
        oblique-scope rotation as ``rotation``, not premultiplied into ``K``.
    dist : array_like, shape (D,)
        Distortion coefficients, dimensionless; their meaning and count are fixed by ``model``:
        radtan 0/4/5/8 ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``, kannala_brandt 4 ``(k1..k4)``,
        division1 1 ``(kappa,)``, division2 2 ``(k1, k2)``. A (1, D) or (D, 1) array, as OpenCV
        returns, is accepted and flattened.
    image_size : tuple of int
        ``(width, height)`` in px, both positive integers.
    model : str
        One of :data:`MODELS`.
    rotation : ImageRotation or None
        Image-plane rotation applied after ``K`` (oblique-viewing scopes), or None.

    Notes
    -----
    Arrays are stored as read-only float64 copies. Equality compares all fields exactly.
    """

    K: np.ndarray
    dist: np.ndarray
    image_size: tuple[int, int]
    model: str = "radtan"
    rotation: ImageRotation | None = None
    _r_u_max: float = field(init=False, repr=False, compare=False, default=math.inf)
    _r_d_max: float = field(init=False, repr=False, compare=False, default=math.inf)

    def __post_init__(self) -> None:
        model = _check_model(self.model)
        K = _check_K(self.K)
        dist = _check_dist(self.dist, model)
        size = _check_image_size(self.image_size)
        if self.rotation is not None and not isinstance(self.rotation, ImageRotation):
            got = type(self.rotation).__name__
            raise InputError(f"rotation must be an endolab.camera.ImageRotation or None; got {got}")
        r_u_max, r_d_max = validity_radii(model, dist)
        for name, value in (("model", model), ("K", K), ("dist", dist), ("image_size", size)):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_r_u_max", r_u_max)
        object.__setattr__(self, "_r_d_max", r_d_max)

    # -- conveniences ---------------------------------------------------------------------------------
    @property
    def fx(self) -> float:
        """Focal length along x, px."""
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        """Focal length along y, px."""
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        """Principal point x, px (before the image rotation)."""
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        """Principal point y, px (before the image rotation)."""
        return float(self.K[1, 2])

    @property
    def skew(self) -> float:
        """Skew ``K[0, 1]``, px."""
        return float(self.K[0, 1])

    @property
    def max_radius_undistorted(self) -> float:
        """Radius of the validity disc in undistorted normalised coordinates (``inf`` if unbounded)."""
        return self._r_u_max

    @property
    def max_radius_distorted(self) -> float:
        """Radius of the validity disc in distorted normalised coordinates (``inf`` if unbounded)."""
        return self._r_d_max

    def projection_matrix(self) -> np.ndarray:
        """The 3x3 matrix ``R_theta,O K`` mapping ``(x_d, y_d, 1)`` to pixels (paper 000, Eq. 3, 5).

        Returns
        -------
        numpy.ndarray, shape (3, 3)
            A new writable array; equal to ``K`` when there is no rotation. It is not a pinhole
            matrix when a rotation is present, so do not pass it to ``cv2.projectPoints``.
        """
        if self.rotation is None:
            return self.K.copy()
        return self.rotation.matrix() @ self.K

    def with_rotation(self, rotation: ImageRotation | None) -> CameraModel:
        """A copy with ``rotation`` replaced (None removes it).

        Parameters
        ----------
        rotation : ImageRotation or None

        Returns
        -------
        CameraModel
        """
        return CameraModel(self.K, self.dist, self.image_size, self.model, rotation)

    def without_distortion(self) -> CameraModel:
        """The pinhole camera with the same ``K``, image size and rotation.

        Returns ``model="radtan"`` with no coefficients: a Kannala-Brandt model with zero
        coefficients is the equidistant projection, not a pinhole, so the model changes too.

        Returns
        -------
        CameraModel
        """
        return CameraModel(self.K, np.zeros(0), self.image_size, "radtan", self.rotation)

    def to_dict(self) -> dict:
        """JSON-serialisable form (plain lists and floats), read back by :meth:`from_dict`.

        Returns
        -------
        dict
            Keys ``format, model, K, dist, image_size, rotation``.
        """
        return {
            "format": _FORMAT,
            "model": self.model,
            "K": self.K.tolist(),
            "dist": self.dist.tolist(),
            "image_size": list(self.image_size),
            "rotation": None if self.rotation is None else self.rotation.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: dict) -> CameraModel:
        """Rebuild a camera from :meth:`to_dict` output (e.g. after ``json.load``).

        Parameters
        ----------
        data : dict
            Keys ``format, model, K, dist, image_size, rotation``.

        Returns
        -------
        CameraModel

        Raises
        ------
        InputError
            If a key is missing or unknown, or the format tag is not ``endolab.CameraModel/1``.
        """
        if not isinstance(data, dict):
            raise InputError(
                f"data must be a dict as produced by CameraModel.to_dict(); got {type(data).__name__}"
            )
        keys = {"format", "model", "K", "dist", "image_size", "rotation"}
        missing, extra = sorted(keys - data.keys()), sorted(data.keys() - keys)
        if missing or extra:
            raise InputError(
                f"data must have exactly the keys {sorted(keys)}; missing {missing}, unknown {extra}"
            )
        if data["format"] != _FORMAT:
            raise InputError(f"data['format'] must be {_FORMAT!r}; got {data['format']!r}")
        rot = data["rotation"]
        if rot is not None:
            if not isinstance(rot, dict) or set(rot) != {"theta_rad", "centre_px"}:
                raise InputError(
                    "data['rotation'] must be None or a dict with keys 'theta_rad' and 'centre_px'"
                )
            rot = ImageRotation(rot["theta_rad"], rot["centre_px"])
        return cls(data["K"], data["dist"], tuple(data["image_size"]), data["model"], rot)

    def __reduce__(self) -> tuple[type[CameraModel], tuple]:
        # rebuild through __init__ so that unpickled arrays are validated and read-only again
        return (CameraModel, (self.K, self.dist, self.image_size, self.model, self.rotation))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CameraModel):
            return NotImplemented
        return (
            self.model == other.model
            and self.image_size == other.image_size
            and self.rotation == other.rotation
            and np.array_equal(self.K, other.K)
            and np.array_equal(self.dist, other.dist)
        )

    def __hash__(self) -> int:
        return hash((self.model, self.image_size, self.rotation, self.K.tobytes(), self.dist.tobytes()))

    def __repr__(self) -> str:
        g = "{:.6g}".format
        dist = "[" + ", ".join(g(v) for v in self.dist) + "]"
        rot = ""
        if self.rotation is not None:
            ox, oy = self.rotation.centre_px
            rot = f", rotation={math.degrees(self.rotation.theta_rad):+.3f} deg about ({g(ox)}, {g(oy)})"
        skew = f", skew={g(self.skew)}" if self.skew else ""
        w, h = self.image_size
        return (
            f"CameraModel({self.model}, {w}x{h} px, fx={g(self.fx)}, fy={g(self.fy)}, "
            f"cx={g(self.cx)}, cy={g(self.cy)}{skew}, dist={dist}{rot})"
        )


def _check_model(model: object) -> str:
    if not isinstance(model, str) or model not in MODELS:
        raise InputError(f"model must be one of {MODELS}; got {model!r}")
    return model


def _check_K(K: ArrayLike) -> np.ndarray:
    K = np.array(as_float_array(K, "K", (3, 3)), copy=True)
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(
            f"K must have positive focal lengths K[0,0]=fx and K[1,1]=fy (px); got fx={K[0, 0]}, fy={K[1, 1]}"
        )
    if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
        raise InputError(
            "K must be upper triangular with last row (0, 0, 1); got "
            f"K[1,0]={K[1, 0]}, last row {K[2].tolist()}. For an oblique-scope image rotation pass "
            "rotation=ImageRotation(...) instead of multiplying it into K"
        )
    K.setflags(write=False)
    return K


def _check_dist(dist: ArrayLike, model: str) -> np.ndarray:
    arr = as_float_array(dist, "dist")
    if arr.ndim > 1 and sum(s > 1 for s in arr.shape) <= 1:
        arr = arr.ravel()
    if arr.ndim != 1:
        raise InputError(f"dist must be a 1-D array of coefficients; got shape {arr.shape}")
    n = arr.size
    if model == "radtan" and n in (12, 14):
        terms = "thin-prism (s1..s4)" if n == 12 else "thin-prism and tilted-sensor (s1..s4, tau_x, tau_y)"
        raise InputError(
            f"dist has {n} coefficients: OpenCV's {terms} terms are not supported by endolab's radtan model; "
            "calibrate without CALIB_THIN_PRISM_MODEL / CALIB_TILTED_MODEL and pass 4, 5 or 8 coefficients"
        )
    if n not in _DIST_LENGTHS[model]:
        allowed = " or ".join(str(k) for k in _DIST_LENGTHS[model])
        raise InputError(
            f"dist for model {model!r} must have {allowed} coefficients {_DIST_NAMES[model]}; got {n}"
        )
    out = np.array(arr, copy=True)
    out.setflags(write=False)
    return out


def _check_image_size(size: Iterable[int]) -> tuple[int, int]:
    try:
        items = tuple(size)
    except TypeError:
        raise InputError(f"image_size must be (width, height) in px; got {size!r}") from None
    ok = len(items) == 2 and all(isinstance(v, Integral) and not isinstance(v, bool) and v > 0 for v in items)
    if not ok:
        raise InputError(f"image_size must be (width, height): two positive integers in px; got {size!r}")
    return (int(items[0]), int(items[1]))


# ----------------------------------------------------------------------------------------------------
# Lens distortion (endolab.distortion) and pixels <-> distorted normalised coordinates
# ----------------------------------------------------------------------------------------------------


def _distort(xy_u: np.ndarray, camera: CameraModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Returns ``(x_d, inside, converged)`` for undistorted normalised points ``(N, 2)``."""
    r_u_max, r_d_max = camera.max_radius_undistorted, camera.max_radius_distorted
    return distort(xy_u, camera.model, camera.dist, r_u_max=r_u_max, r_d_max=r_d_max)


def _undistort(xy_d: np.ndarray, camera: CameraModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Returns ``(x_u, inside, converged)`` for distorted normalised points ``(N, 2)``."""
    r_u_max, r_d_max = camera.max_radius_undistorted, camera.max_radius_distorted
    return undistort(xy_d, camera.model, camera.dist, r_u_max=r_u_max, r_d_max=r_d_max)


def _to_pixels(xy_d: np.ndarray, camera: CameraModel) -> np.ndarray:
    """``u = R_theta,O K (x_d, 1)`` (paper 000, Eq. 3 and 5)."""
    K = camera.K
    pix = np.column_stack(
        (K[0, 0] * xy_d[:, 0] + K[0, 1] * xy_d[:, 1] + K[0, 2], K[1, 1] * xy_d[:, 1] + K[1, 2])
    )
    if camera.rotation is not None:
        pix = _rotate(pix, camera.rotation.theta_rad, camera.rotation.centre_px)
    return pix


def _from_pixels(pix: np.ndarray, camera: CameraModel) -> np.ndarray:
    """``x_d = K^-1 R_theta,O^-1 u``: the rotation is undone first."""
    if camera.rotation is not None:
        pix = _rotate(pix, -camera.rotation.theta_rad, camera.rotation.centre_px)
    K = camera.K
    y = (pix[:, 1] - K[1, 2]) / K[1, 1]
    x = (pix[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return np.column_stack((x, y))


# ----------------------------------------------------------------------------------------------------
# Argument checks and the outside-region policy
# ----------------------------------------------------------------------------------------------------


def _check_camera(camera: object) -> CameraModel:
    if not isinstance(camera, CameraModel):
        raise InputError(f"camera must be an endolab.camera.CameraModel; got {type(camera).__name__}")
    return camera


def _check_policy(value: str, name: str) -> str:
    if value not in ("raise", "nan"):
        raise InputError(f"{name} must be 'raise' or 'nan'; got {value!r}")
    return value


def _apply_policy(
    out: np.ndarray,
    inside: np.ndarray,
    converged: np.ndarray,
    *,
    name: str,
    camera: CameraModel,
    outside: str,
    radius_kind: str,
) -> np.ndarray:
    """Raise for rows outside the validity disc / not converged, or set them to NaN."""
    fail = ~converged & inside
    if outside == "nan":
        out[~(inside & converged)] = np.nan
        return out
    n_out, n_fail = int(np.count_nonzero(~inside)), int(np.count_nonzero(fail))
    if n_out:
        limit = camera.max_radius_undistorted if radius_kind == "undistorted" else camera.max_radius_distorted
        also = f" (and {n_fail} more did not converge)" if n_fail else ""
        raise InputError(
            f"{name}: {n_out} of {len(out)} point(s) lie outside the region where the {camera.model} model "
            f"is invertible{also}: the {radius_kind} normalised radius must be < {limit:.6g}, beyond which "
            "the lens profile folds back or passes 90 deg; remove them or pass outside='nan' to get NaN rows"
        )
    if n_fail:
        raise ConvergenceError(
            f"{name}: the {camera.model} inversion did not converge to {TOL:g} for {n_fail} of {len(out)} "
            "point(s); they are probably at the edge of the model's validity region. Pass outside='nan' "
            "to get NaN rows for them"
        )
    return out


# ----------------------------------------------------------------------------------------------------
# Public functions
# ----------------------------------------------------------------------------------------------------


def project_points(
    p_cam: ArrayLike, camera: CameraModel, *, behind: str = "raise", outside: str = "raise"
) -> np.ndarray:
    """Project 3-D points in the camera frame to pixels: ``u = R_theta,O K (distort(X/Z, Y/Z), 1)``.

    Equal to ``cv2.projectPoints`` (radtan) / ``cv2.fisheye.projectPoints`` (kannala_brandt) when
    there is no rotation and no skew; unlike them it honours the image rotation (paper 000, Eq. 3, 5)
    and the skew ``K[0, 1]``, and refuses points outside the model's validity region.

    Parameters
    ----------
    p_cam : array_like, shape (N, 3)
        Points in the camera frame, mm.
    camera : CameraModel
    behind : {"raise", "nan"}
        Points with ``z <= 0`` raise :class:`InputError`; ``"nan"`` gives NaN rows for them instead.
    outside : {"raise", "nan"}
        Points outside the validity disc (:attr:`CameraModel.max_radius_undistorted`) raise
        :class:`InputError`; ``"nan"`` gives NaN rows for them instead.

    Returns
    -------
    numpy.ndarray, shape (N, 2)
        Pixel coordinates, px.

    Raises
    ------
    InputError
        Bad shapes or NaN, points behind the camera, points outside the validity region.
    ConvergenceError
        The division2 inversion failed to converge (not expected inside the validity region).
    """
    return _project(p_cam, camera, "p_cam", behind, outside)


def project_grid(
    p_grid: ArrayLike,
    T_cam_grid: ArrayLike,
    camera: CameraModel,
    *,
    behind: str = "raise",
    outside: str = "raise",
) -> np.ndarray:
    """Transform points from the grid frame to the camera frame, then :func:`project_points`.

    ``p_cam = T_cam_grid @ p_grid``. An OpenCV pose ``(rvec, tvec)`` of the grid is ``T_cam_grid``.

    Parameters
    ----------
    p_grid : array_like, shape (N, 3)
        Points in the grid (pattern) frame, mm.
    T_cam_grid : array_like, shape (4, 4)
        Rigid transform from grid to camera coordinates, mm.
    camera : CameraModel
    behind, outside : {"raise", "nan"}
        As in :func:`project_points`.

    Returns
    -------
    numpy.ndarray, shape (N, 2)
        Pixel coordinates, px.
    """
    p = as_float_array(p_grid, "p_grid", (None, 3))
    T = _check_rigid(T_cam_grid, "T_cam_grid")
    p_cam = p @ T[:3, :3].T + T[:3, 3]
    return _project(p_cam, camera, "p_grid (mapped by T_cam_grid)", behind, outside)


def _check_rigid(T: ArrayLike, name: str) -> np.ndarray:
    T = as_float_array(T, name, (4, 4))
    R = T[:3, :3]
    if not np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise InputError(f"{name} must have last row (0, 0, 0, 1); got {T[3].tolist()}")
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > 1e-6 or np.linalg.det(R) <= 0:
        raise InputError(
            f"{name} must be a rigid transform (rotation block orthonormal with det +1); got "
            f"max |R^T R - I| = {err:.2g}, det = {np.linalg.det(R):.6g}; re-orthonormalise it (e.g. by SVD)"
        )
    return T


def _project(p: ArrayLike, camera: CameraModel, name: str, behind: str, outside: str) -> np.ndarray:
    camera = _check_camera(camera)
    _check_policy(behind, "behind")
    _check_policy(outside, "outside")
    p = as_float_array(p, name, (None, 3))
    front = p[:, 2] > 0
    n_behind = int(np.count_nonzero(~front))
    if n_behind and behind == "raise":
        raise InputError(
            f"{name}: {n_behind} of {len(p)} point(s) have z <= 0 (on or behind the camera, z is the optical "
            "axis in mm); remove them or pass behind='nan' to get NaN rows for them"
        )
    out = np.full((len(p), 2), np.nan)
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused below, by name
        xy_u = p[front, :2] / p[front, 2:3]
        xy_d, inside, converged = _distort(xy_u, camera)
        xy_d = _apply_policy(
            xy_d, inside, converged, name=name, camera=camera, outside=outside, radius_kind="undistorted"
        )
        out[front] = _to_pixels(xy_d, camera)
    lost = front & ~np.isfinite(out).all(axis=1)  # the input is finite (as_float_array refuses NaN)
    if outside == "raise" and lost.any():
        raise InputError(
            f"{name}: {int(lost.sum())} of {len(p)} point(s) are too far off the optical axis to project "
            "(the projection overflows float64); check their units (mm) and frame, or pass outside='nan'"
        )
    return out


def distort_normalized(xy_u: ArrayLike, camera: CameraModel, *, outside: str = "raise") -> np.ndarray:
    """Apply the lens distortion in normalised coordinates: ``x_d = distort(x_u)``.

    No ``K`` and no image rotation are involved. For the division models this is the inverse of
    the model's defining map (closed form for division1, bracketed Newton for division2).

    Parameters
    ----------
    xy_u : array_like, shape (N, 2)
        Undistorted normalised coordinates ``(X/Z, Y/Z)``, dimensionless.
    camera : CameraModel
    outside : {"raise", "nan"}
        Policy for points outside the validity disc (:attr:`CameraModel.max_radius_undistorted`).

    Returns
    -------
    numpy.ndarray, shape (N, 2)
        Distorted normalised coordinates, dimensionless.
    """
    camera = _check_camera(camera)
    _check_policy(outside, "outside")
    xy = as_float_array(xy_u, "xy_u", (None, 2))
    out, inside, converged = _distort(xy, camera)
    return _apply_policy(
        out, inside, converged, name="xy_u", camera=camera, outside=outside, radius_kind="undistorted"
    )


def undistort_normalized(xy_d: ArrayLike, camera: CameraModel, *, outside: str = "raise") -> np.ndarray:
    """Remove the lens distortion in normalised coordinates: ``x_u = distort^-1(x_d)``.

    radtan: vectorised 2-D Newton from ``x_u = x_d`` until ``|distort(x_u) - x_d| <= 1e-12``
    (times ``max(1, |x_d|)``), at most 100 iterations; kannala_brandt: Newton on theta, bracketed
    in [0, fold or 90 deg], to the same tolerance (or until the bracket is at machine precision);
    division models: closed form ``x_u = x_d / (1 + k1 r_d^2 + k2 r_d^4)``.

    Parameters
    ----------
    xy_d : array_like, shape (N, 2)
        Distorted normalised coordinates ``K^-1 u`` (after undoing any image rotation), dimensionless.
    camera : CameraModel
    outside : {"raise", "nan"}
        Policy for points outside the validity disc (:attr:`CameraModel.max_radius_distorted`) and,
        with ``"nan"``, for points whose iteration did not converge.

    Returns
    -------
    numpy.ndarray, shape (N, 2)
        Undistorted normalised coordinates, dimensionless.

    Raises
    ------
    InputError
        Bad shapes or NaN; points outside the validity region.
    ConvergenceError
        The iteration did not reach the tolerance for some points (the message says how many).
    """
    camera = _check_camera(camera)
    _check_policy(outside, "outside")
    xy = as_float_array(xy_d, "xy_d", (None, 2))
    return _undistort_checked(xy, camera, "xy_d", outside)


def _undistort_checked(xy_d: np.ndarray, camera: CameraModel, name: str, outside: str) -> np.ndarray:
    out, inside, converged = _undistort(xy_d, camera)
    return _apply_policy(
        out, inside, converged, name=name, camera=camera, outside=outside, radius_kind="distorted"
    )


def undistort_points(pixels: ArrayLike, camera: CameraModel, *, outside: str = "raise") -> np.ndarray:
    """Pixels to undistorted normalised coordinates: undo the rotation, then ``K``, then distortion.

    Parameters
    ----------
    pixels : array_like, shape (N, 2)
        Observed (distorted, rotated) pixel coordinates, px.
    camera : CameraModel
    outside : {"raise", "nan"}
        As in :func:`undistort_normalized`.

    Returns
    -------
    numpy.ndarray, shape (N, 2)
        Undistorted normalised coordinates ``(X/Z, Y/Z)``, dimensionless.
    """
    camera = _check_camera(camera)
    _check_policy(outside, "outside")
    pix = as_float_array(pixels, "pixels", (None, 2))
    return _undistort_checked(_from_pixels(pix, camera), camera, "pixels", outside)


def unproject(pixels: ArrayLike, camera: CameraModel, *, outside: str = "raise") -> np.ndarray:
    """Pixels to unit viewing rays in the camera frame (the inverse of :func:`project_points`).

    Parameters
    ----------
    pixels : array_like, shape (N, 2)
        Pixel coordinates, px.
    camera : CameraModel
    outside : {"raise", "nan"}
        As in :func:`undistort_normalized`; with ``"nan"`` invalid pixels give NaN rays.

    Returns
    -------
    numpy.ndarray, shape (N, 3)
        Unit direction vectors in the camera frame (``z > 0``), dimensionless.
    """
    xy = undistort_points(pixels, camera, outside=outside)
    rays = np.column_stack((xy, np.ones(len(xy))))
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def reprojection_residuals(image_points: ArrayLike, projected: ArrayLike) -> np.ndarray:
    """Per-point residual ``image_points - projected`` (observed minus predicted), px.

    Parameters
    ----------
    image_points : array_like, shape (N, 2)
        Detected pixel coordinates, px.
    projected : array_like, shape (N, 2)
        Predicted pixel coordinates (e.g. from :func:`project_grid`), px.

    Returns
    -------
    numpy.ndarray, shape (N, 2)
        Residuals, px.
    """
    obs = as_float_array(image_points, "image_points", (None, 2))
    pred = as_float_array(projected, "projected", (None, 2))
    check_same_length(image_points=obs, projected=pred)
    return obs - pred


def reprojection_rms(image_points: ArrayLike, projected: ArrayLike) -> float:
    """Root mean square over points of the Euclidean reprojection error, px.

    ``rms = sqrt(sum_i |image_points_i - projected_i|^2 / N)``. This is the number
    ``cv2.calibrateCamera`` returns (``sqrt(sum of squared point distances / number of points)``), and
    ``sqrt(2)`` times the RMS over individual x and y coordinates.

    Parameters
    ----------
    image_points : array_like, shape (N, 2)
        Detected pixel coordinates, px; N >= 1.
    projected : array_like, shape (N, 2)
        Predicted pixel coordinates, px.

    Returns
    -------
    float
        RMS reprojection error, px.
    """
    res = reprojection_residuals(image_points, projected)
    if len(res) == 0:
        raise InputError("image_points needs at least 1 point to compute an RMS; got 0")
    return float(np.sqrt(np.mean(np.sum(res * res, axis=1))))
