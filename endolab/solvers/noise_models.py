"""Noise models of tracked poses, shared by every solver and bound that takes measured poses.

Convention (the hand-eye family's, :mod:`endolab.solvers.handeye_model`): a measured pose is
``T (+) (w, rho) = (R exp([w]), t + rho)`` of the true ``T = (R, t)``, ``w`` (rad) in the body
(``src``) frame, ``rho`` (mm) in the ``dst`` frame, ``xi = (w, rho)`` rotation first.

:class:`PoseNoise`
    Independent (white) Gaussian noise of each pose: isotropic ``(rot_sigma_rad, trans_sigma_mm)``,
    a fixed ``(6, 6)`` or per-pose ``(N, 6, 6)`` covariance, or a function of the pose,
    ``cov(T_dst_src) -> (6, 6)``. Presets: :meth:`PoseNoise.from_marker_noise` (a marker tool whose
    spheres are each measured with isotropic noise) and :meth:`PoseNoise.from_datasheet` (the same from
    a data sheet's RMS or 95 % figure). The simulator's tracker models and NDI's figures per device
    are turned into these by :mod:`endolab.sim.tracker_noise`.
:class:`SystematicField`
    A smooth systematic error shared by nearby poses (an optical tracker's volumetric accuracy, an EM
    field's distortion): a Gaussian process over position with a squared-exponential kernel of
    length ``correlation_length_mm``, seen by each pose through its markers. It is white over
    devices but correlated between the poses of one device; the bounds take it as ``correlated=``.

Rigid-fit propagation (:func:`rigid_fit_gain`, :func:`rigid_fit_covariance`): the pose of a marker
tool is the least-squares fit of its geometry to the measured spheres (Arun et al. 1987); to first
order its error is ``xi = H^-1 sum_k G_k^T e_k`` with ``G_k = [-R [P_k]_x, I]`` (a pose error moves
sphere ``k`` by ``G_k xi``) and ``H = sum_k G_k^T G_k``, so sphere errors of covariance ``S`` give
``cov(xi) = H^-1 G^T S G H^-1`` (isotropic ``sigma^2 I``: ``sigma^2 H^-1``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, cast

import numpy as np
from numpy.typing import ArrayLike

from .. import se3
from .._validate import as_float_array, check_positive
from ..errors import InputError

__all__ = [
    "CHI3_95",
    "PoseNoise",
    "SystematicField",
    "sqrt_information",
    "sigma_from_rms",
    "sigma_from_ci95",
    "rigid_fit_gain",
    "rigid_fit_covariance",
]

#: 95 % point of the chi distribution with 3 degrees of freedom, ``sqrt(chi2.ppf(0.95, 3))``: the
#: 3-D error of an isotropic Gaussian with per-axis sd ``sigma`` is below ``CHI3_95 * sigma`` in 95 %
#: of measurements.
CHI3_95 = 2.7954834829151074


def sigma_from_rms(rms_3d: float) -> float:
    """Per-axis standard deviation of an isotropic 3-D Gaussian error of 3-D RMS ``rms_3d``: ``/ sqrt(3)``."""
    return check_positive(rms_3d, "rms_3d") / np.sqrt(3.0)


def sigma_from_ci95(ci95_3d: float) -> float:
    """Per-axis standard deviation of an isotropic 3-D Gaussian error whose 3-D magnitude is below
    ``ci95_3d`` in 95 % of measurements (a data sheet's "95 % CI"): ``ci95_3d / CHI3_95``."""
    return check_positive(ci95_3d, "ci95_3d") / CHI3_95


# ==================================================================================================
# white noise of each pose


@dataclass(frozen=True, eq=False)
class PoseNoise:
    """Gaussian noise of measured poses: ``R_meas = R_true exp(w)``, ``t_meas = t_true + rho``.

    ``w`` (rad) is the rotation error in the body (``src``) frame, ``rho`` (mm) the translation error
    in the ``dst`` frame; the errors of different poses are independent. Give either the two
    isotropic standard deviations or ``covariance``.

    Parameters
    ----------
    rot_sigma_rad : float, optional
        Standard deviation of each component of ``w``, rad (> 0).
    trans_sigma_mm : float, optional
        Standard deviation of each component of ``rho``, mm (> 0).
    covariance : array_like, shape (6, 6) or (N, 6, 6), or callable, optional
        Covariance of ``(w, rho)``, rad^2, rad mm, mm^2; one per pose or shared. Or a function of the
        (measured or true) pose, ``covariance(T_dst_src (4, 4)) -> (6, 6)``: a depth-dependent
        tracker (:mod:`endolab.sim.tracker_noise`).
    stacked : bool
        With a callable ``covariance``: it maps a stack ``(N, 4, 4) -> (N, 6, 6)`` instead.
    note : str
        Where the model comes from (presets fill it in).
    """

    rot_sigma_rad: float | None = None
    trans_sigma_mm: float | None = None
    covariance: np.ndarray | Callable | None = None
    stacked: bool = False
    note: str = ""

    def __post_init__(self) -> None:
        have_sigmas = self.rot_sigma_rad is not None or self.trans_sigma_mm is not None
        if have_sigmas == (self.covariance is not None):
            raise InputError(
                "PoseNoise needs either rot_sigma_rad and trans_sigma_mm, or covariance (6, 6); got "
                + ("both" if have_sigmas else "neither")
            )
        if self.stacked and not callable(self.covariance):
            raise InputError("PoseNoise(stacked=True) describes a covariance function; pass covariance=f")
        if callable(self.covariance):
            return
        if have_sigmas:
            if self.rot_sigma_rad is None or self.trans_sigma_mm is None:
                raise InputError("PoseNoise needs both rot_sigma_rad and trans_sigma_mm")
            s_r = check_positive(self.rot_sigma_rad, "rot_sigma_rad")
            s_t = check_positive(self.trans_sigma_mm, "trans_sigma_mm")
            cov = np.diag([s_r**2] * 3 + [s_t**2] * 3)
        else:
            cov = np.array(as_float_array(self.covariance, "covariance", (6, 6), batch=True))
            _check_spd(cov, "covariance")
        cov.setflags(write=False)
        object.__setattr__(self, "covariance", cov)

    @property
    def is_isotropic(self) -> bool:
        """Given as ``(rot_sigma_rad, trans_sigma_mm)``."""
        return self.rot_sigma_rad is not None

    @property
    def is_function(self) -> bool:
        """The covariance is a function of the pose."""
        return callable(self.covariance)

    def covariances(self, T: ArrayLike | None = None, n: int | None = None) -> np.ndarray:
        """The covariance of each pose, shape (N, 6, 6).

        Parameters
        ----------
        T : array_like, shape (N, 4, 4), optional
            The poses (needed by a covariance function; ``N`` from it otherwise).
        n : int, optional
            The number of poses when ``T`` is not given.

        Raises
        ------
        InputError
            A function without poses, a per-pose covariance of the wrong length, or a function
            returning something other than symmetric positive definite (6, 6) matrices.
        """
        if not self.is_function:
            cov = cast(np.ndarray, self.covariance)
            m = (
                len(np.asarray(T))
                if T is not None
                else n
                if n is not None
                else (len(cov) if cov.ndim == 3 else 1)
            )
            full = cov if cov.ndim == 3 else np.broadcast_to(cov, (m, 6, 6))
            if len(full) != m:
                raise InputError(
                    f"PoseNoise.covariance holds {len(full)} covariances for {m} poses; pass one or {m}"
                )
            return full
        if T is None:
            raise InputError("this PoseNoise is a function of the pose: pass the poses T (N, 4, 4)")
        T = np.asarray(T, float)
        fn = cast(Callable, self.covariance)
        raw = fn(T) if self.stacked else [fn(Ti) for Ti in T]
        cov = as_float_array(raw, "PoseNoise.covariance(T)", (len(T), 6, 6))
        _check_spd(cov, "PoseNoise.covariance(T)")
        return cov

    def sqrt_information(self, n: int, T: ArrayLike | None = None) -> np.ndarray:
        """Whitening matrices ``W`` with ``W^T W = covariance^-1``, shape (n, 6, 6).

        ``T`` (n, 4, 4), the poses, is needed when the covariance is a function of the pose.
        """
        if self.is_function:
            return sqrt_information(np.linalg.inv(self.covariances(T)))
        covariance = cast(np.ndarray, self.covariance)  # an array after __post_init__
        cov = covariance if covariance.ndim == 3 else np.broadcast_to(covariance, (n, 6, 6))
        if len(cov) != n:
            raise InputError(
                f"PoseNoise.covariance holds {len(cov)} covariances for {n} poses; pass one or {n}"
            )
        return sqrt_information(np.linalg.inv(cov))

    @classmethod
    def from_marker_noise(cls, p_tool_markers: ArrayLike, sigma_mm: float, *, note: str = "") -> PoseNoise:
        """The pose noise of a marker tool whose spheres are each measured with isotropic noise.

        ``cov(T) = sigma^2 H(T)^-1`` (:func:`rigid_fit_covariance`): it depends on the tool's rotation
        (``rho`` is in the tracker frame), so the result is a function of the pose.

        Parameters
        ----------
        p_tool_markers : array_like, shape (K, 3)
            Sphere centres in the tool frame, mm (K >= 3, not collinear).
        sigma_mm : float
            Per-axis standard deviation of each sphere's position, mm (> 0).
        note : str
        """
        P = _check_markers(p_tool_markers)
        s = check_positive(sigma_mm, "sigma_mm")

        def cov(T: np.ndarray) -> np.ndarray:
            S = np.broadcast_to(s**2 * np.eye(3), (len(T), len(P), 3, 3))
            return rigid_fit_covariance(T, P, S)

        return cls(covariance=cov, stacked=True, note=note or f"{len(P)} spheres, {s:.4g} mm per axis")

    @classmethod
    def from_datasheet(
        cls, accuracy_mm: float, p_tool_markers: ArrayLike, *, statistic: str = "rms", note: str = ""
    ) -> PoseNoise:
        """The pose noise of a marker tool from a data sheet's single-marker 3-D accuracy figure.

        The figure is taken as the 3-D error of each sphere, isotropic Gaussian and independent
        between spheres and poses: per-axis ``sigma = rms / sqrt(3)`` (``statistic="rms"``) or
        ``sigma = ci95 / CHI3_95`` (``statistic="ci95"``: 95 % of the 3-D errors below the figure, the
        chi distribution with 3 degrees of freedom). Real errors are neither Gaussian nor isotropic, so
        the two figures of one device give different sigmas (NDI's 0.25 mm RMS and 0.35 mm 95 %:
        0.144 and 0.125 mm). Then :meth:`from_marker_noise`.

        Parameters
        ----------
        accuracy_mm : float
            The figure, mm.
        p_tool_markers : array_like, shape (K, 3)
        statistic : {"rms", "ci95"}
        note : str
        """
        if statistic not in ("rms", "ci95"):
            raise InputError(f"statistic must be 'rms' or 'ci95'; got {statistic!r}")
        s = sigma_from_rms(accuracy_mm) if statistic == "rms" else sigma_from_ci95(accuracy_mm)
        return cls.from_marker_noise(p_tool_markers, s, note=note or f"{accuracy_mm:g} mm ({statistic})")


def _check_spd(cov: np.ndarray, name: str) -> None:
    sym = np.abs(cov - np.swapaxes(cov, -1, -2)).max()
    if sym > 1e-9 * max(np.abs(cov).max(), 1e-300) or np.any(np.linalg.eigvalsh(cov) <= 0):
        raise InputError(f"{name} must be symmetric positive definite")


def sqrt_information(info: np.ndarray) -> np.ndarray:
    """``W`` with ``W^T W = info`` (upper Cholesky factor), stacked."""
    return np.swapaxes(np.linalg.cholesky(info), -1, -2)


def _check_markers(p_tool_markers: ArrayLike) -> np.ndarray:
    P = as_float_array(p_tool_markers, "p_tool_markers", (None, 3), min_rows=3)
    s = np.linalg.svd(P - P.mean(0), compute_uv=False)
    if s[1] < 1e-6 * max(s[0], 1.0):
        raise InputError("p_tool_markers are collinear: the pose about their line is not determined")
    return P


# ==================================================================================================
# rigid-fit propagation


def rigid_fit_gain(T_tracker_tool: np.ndarray, p_tool_markers: np.ndarray) -> np.ndarray:
    """First-order gain of a least-squares rigid fit: ``xi = sum_k M_k e_k``, shape (N, K, 6, 3).

    Parameters
    ----------
    T_tracker_tool : numpy.ndarray, shape (N, 4, 4)
        The tool's poses, mm.
    p_tool_markers : numpy.ndarray, shape (K, 3)
        Its spheres in the tool frame, mm.

    Returns
    -------
    numpy.ndarray, shape (N, K, 6, 3)
        ``M_k = H^-1 G_k^T``, ``G_k = [-R [P_k]_x, I]``, ``H = sum_k G_k^T G_k``: the pose error
        ``(w rad, rho mm)`` per mm of error of sphere ``k`` (tracker frame).
    """
    R = T_tracker_tool[:, :3, :3]
    n, k = len(R), len(p_tool_markers)
    G = np.concatenate(
        [-R[:, None] @ se3.hat(p_tool_markers)[None], np.broadcast_to(np.eye(3), (n, k, 3, 3))], 3
    )  # (N, K, 3, 6)
    H = np.einsum("nkai,nkaj->nij", G, G)
    return np.linalg.solve(H[:, None], np.swapaxes(G, 2, 3))


def rigid_fit_covariance(
    T_tracker_tool: np.ndarray, p_tool_markers: np.ndarray, marker_cov: np.ndarray
) -> np.ndarray:
    """Covariance (N, 6, 6) of ``(w rad, rho mm)`` of a rigid fit to spheres with independent errors.

    Parameters
    ----------
    T_tracker_tool : numpy.ndarray, shape (N, 4, 4)
    p_tool_markers : numpy.ndarray, shape (K, 3)
    marker_cov : numpy.ndarray, shape (N, K, 3, 3)
        Covariance of each sphere's measured position, tracker frame, mm^2.

    Returns
    -------
    numpy.ndarray, shape (N, 6, 6)
        ``sum_k M_k S_k M_k^T`` (:func:`rigid_fit_gain`).
    """
    M = rigid_fit_gain(T_tracker_tool, p_tool_markers)
    C = np.einsum("nkia,nkab,nkjb->nij", M, marker_cov, M)
    return 0.5 * (C + np.swapaxes(C, 1, 2))


# ==================================================================================================
# systematic error shared by nearby poses


Loading = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True, eq=False)
class SystematicField:
    """A smooth systematic tracker error, shared by nearby poses: a Gaussian process over position.

    Model: ``f`` is a vector field over the tracker frame with ``d`` independent components, each a
    zero-mean Gaussian process with covariance ``k(p, p') = exp(-|p - p'|^2 / (2 l^2))``
    (squared-exponential, correlation length ``l``). ``endolab.sim``'s systematic fields are random
    Fourier features of exactly this kernel (:class:`endolab.sim.trackers.OpticalTracker`), so over
    devices this is their covariance. Pose ``i`` sees the field at points ``p_ik`` (its spheres, or
    its origin) through loadings ``L_ik`` (6 x d, amplitude and rigid fit folded in):
    ``xi_i = sum_k L_ik f(p_ik)``, hence
    ``cov(xi_i, xi_j) = sum_kl L_ik L_jl^T k(p_ik, p_jl)``.

    Over many devices the field is one more random error; within one device it is a bias that changes
    smoothly with position, so poses closer than ``l`` share most of it. A common part is absorbed by
    the parameters it cannot be told from (a tracker-frame shift by the pattern's pose), which is why
    an estimate can beat a bound that treats the error as independent between poses.

    Parameters
    ----------
    correlation_length_mm : float
        ``l`` (mm, > 0).
    loading : callable
        ``loading(T (N, 4, 4)) -> (p (N, K, 3) mm, L (N, K, 6, d))``.
    note : str
        Where the model comes from.
    """

    correlation_length_mm: float
    loading: Loading
    note: str = ""

    def __post_init__(self) -> None:
        check_positive(self.correlation_length_mm, "correlation_length_mm")
        if not callable(self.loading):
            raise InputError("SystematicField.loading must be a function T (N, 4, 4) -> (points, loadings)")

    def covariance(self, T: ArrayLike, *, between_poses_only: bool = False) -> np.ndarray:
        """Joint covariance (6N, 6N) of the pose errors ``(xi_1, ..., xi_N)`` (pose-major), rad, mm.

        Parameters
        ----------
        T : array_like, shape (N, 4, 4)
            The (true) poses, mm.
        between_poses_only : bool
            Zero the diagonal (6, 6) blocks: only the covariance between different poses (what the
            bounds add to a per-pose ``tracker_noise`` that already holds each pose's own share).
        """
        T = np.asarray(T, float)
        p, L = self.loading(T)
        n, k = p.shape[:2]
        d2 = np.sum((p.reshape(-1, 1, 3) - p.reshape(1, -1, 3)) ** 2, axis=-1)
        K = np.exp(-0.5 * d2 / self.correlation_length_mm**2).reshape(n, k, n, k)
        M = np.einsum("ikac,ikjl->iacjl", L, K)
        C = np.einsum("iacjl,jlbc->iajb", M, L)
        if between_poses_only:
            C[np.arange(n), :, np.arange(n), :] = 0.0
        C = C.reshape(6 * n, 6 * n)
        return 0.5 * (C + C.T)

    def marginal(self, T: ArrayLike) -> np.ndarray:
        """The covariance (N, 6, 6) of each pose's own error (the diagonal blocks of :meth:`covariance`)."""
        T = np.asarray(T, float)
        p, L = self.loading(T)
        d2 = np.sum((p[:, :, None] - p[:, None]) ** 2, axis=-1)
        K = np.exp(-0.5 * d2 / self.correlation_length_mm**2)
        return np.einsum("nkac,nkl,nlbc->nab", L, K, L)

    def with_white(self, white: PoseNoise) -> PoseNoise:
        """The per-pose (marginal) noise of this field plus independent noise ``white``: each pose's
        total covariance, as a function of the pose (what a bound's ``tracker_noise`` is with
        ``correlated=`` this field)."""
        if not isinstance(white, PoseNoise):
            raise InputError(f"white must be a PoseNoise; got {type(white).__name__}")

        def cov(T: np.ndarray) -> np.ndarray:
            return white.covariances(T) + self.marginal(T)

        return PoseNoise(covariance=cov, stacked=True, note=f"{white.note} + {self.note}".strip(" +"))

    @classmethod
    def at_origin(
        cls, amplitude_mm: float, correlation_length_mm: float, *, rot_amplitude_rad: float = 0.0
    ) -> SystematicField:
        """A field seen at the tool's origin: a position error of per-axis sd ``amplitude_mm`` and an
        optional rotation error (tracker frame) of per-axis sd ``rot_amplitude_rad``, independent.

        The low-order model for a 6-DOF sensor (EM) or a tool whose markers are close together.
        """
        a = check_positive(amplitude_mm, "amplitude_mm", allow_zero=True)
        b = check_positive(rot_amplitude_rad, "rot_amplitude_rad", allow_zero=True)
        if a == 0 and b == 0:
            raise InputError("SystematicField.at_origin needs amplitude_mm or rot_amplitude_rad > 0")

        def loading(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            L = np.zeros((len(T), 1, 6, 6))
            L[:, 0, :3, :3] = b * np.swapaxes(T[:, :3, :3], 1, 2)  # w = R^T w_tracker
            L[:, 0, 3:, 3:] = a * np.eye(3)
            return T[:, None, :3, 3], L

        return cls(
            correlation_length_mm,
            loading,
            f"{a:g} mm, {b:g} rad at the origin, l = {correlation_length_mm:g}",
        )

    @classmethod
    def on_markers(
        cls,
        p_tool_markers: ArrayLike,
        amplitude: float | Callable[[np.ndarray], np.ndarray],
        correlation_length_mm: float,
        *,
        note: str = "",
    ) -> SystematicField:
        """A field of sphere position errors, seen by a marker tool through its rigid fit.

        Parameters
        ----------
        p_tool_markers : array_like, shape (K, 3)
            Sphere centres in the tool frame, mm.
        amplitude : float or callable
            Per-axis sd of the field, mm; or ``amplitude(p (M, 3)) -> D (M, 3, 3)``, the field at
            ``p`` being ``D(p) f(p)`` (an anisotropic, position-dependent scale: larger along the
            viewing ray and farther from the bar).
        correlation_length_mm : float
        note : str
        """
        P = _check_markers(p_tool_markers)
        amp = amplitude if callable(amplitude) else check_positive(amplitude, "amplitude")

        def loading(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            p = np.einsum("nij,kj->nki", T[:, :3, :3], P) + T[:, None, :3, 3]
            M = rigid_fit_gain(T, P)
            if callable(amp):
                D = np.asarray(amp(p.reshape(-1, 3)), float).reshape(p.shape + (3,))
                return p, M @ D
            return p, M * amp

        return cls(correlation_length_mm, loading, note)
