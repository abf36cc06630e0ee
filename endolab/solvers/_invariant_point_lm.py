"""Levenberg-Marquardt kernel of :mod:`endolab.solvers.invariant_point` (private; inputs already checked).

The model is paper 002's Eq. 3, ``e_i = R_i (R_X p_i + t_X) + t_i - q`` (tracker frame, mm), with the
parameters ``(w, t_X, q)``, ``R_X <- exp([w]) R_X`` and the Jacobian ``[-R_i [R_X p_i]_x, R_i, -I]``;
see :func:`lm` for the weights.

The arithmetic that decides an iteration (residuals, weights, normal equations, costs) is evaluated
operation for operation as the solver always has, and only the work that did not feed it is gone
(products computed twice, information matrices computed and discarded, the median by full sorting
machinery, a costly concatenation per iteration). This is deliberate: close to convergence the
accept / reject test ``cost(x + d) <= cost(x)`` compares two costs whose difference is of the order
of their rounding error (residuals of 0.1 mm formed from tracker coordinates of 1000 mm), so any
reordering of the arithmetic changes the iteration count and moves the estimate within the stopping
tolerance (up to 1e-7 mm). ``tests/test_progressive_reference.py`` checks that the estimates are those
recorded before this kernel was written.

A full tracker pose covariance per frame (``Noise.S``, from a
:class:`~endolab.solvers.noise_models.PoseNoise`) adds ``G_i S_i G_i^T`` to the residual covariance
(:func:`pose_jacobian`); the final least-squares stage then minimises the cost with its weights'
dependence on ``(R_X, q)`` included (:func:`_weight_gradient`), the maximum-likelihood estimate to
first order, rather than the fixed point of reweighting that the isotropic options keep.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np

from .. import se3
from ..errors import ConvergenceError

__all__ = ["Noise", "Params", "lm", "flag", "residuals", "pose_jacobian"]

Params = tuple[np.ndarray, np.ndarray, np.ndarray]  # (R_X, t_X, q) of the LM state
_LOSS_C = {"huber": 1.345, "cauchy": 2.385}  # 95 % efficiency constants, in units of the noise sd
_EYE = np.eye(3)
_EYE.setflags(write=False)


@dataclass(frozen=True)
class Noise:
    """The noise model: camera-point covariances (N, 3, 3) mm^2 (unit when unknown), tracker sigmas,
    or tracker pose covariances ``S`` (N, 6, 6) (``(w rad, rho mm)``, ``R exp([w])``, ``t + rho``)."""

    C: np.ndarray
    s_t: float
    s_r: float
    known: bool
    S: np.ndarray | None = None

    @property
    def iso(self) -> bool:
        """Isotropic noise of unknown variance: unit information (rotations preserve it)."""
        return not self.known and not (self.s_r or self.s_t) and self.S is None

    def subset(self, idx: np.ndarray) -> Noise:
        """The model of frames ``idx``."""
        return Noise(self.C[idx], self.s_t, self.s_r, self.known, None if self.S is None else self.S[idx])


def pose_jacobian(T: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``G_i = [-[q - t_i]_x R_i, I]`` (N, 3, 6): how a scope pose error ``(w, rho)`` (``R exp([w])``,
    ``t + rho``) moves the residual ``T_i X p_i - q`` of the point ``q`` (mm)."""
    R = T[:, :3, :3]
    return np.concatenate([-se3.hat(q - T[:, :3, 3]) @ R, np.broadcast_to(_EYE, (len(T), 3, 3))], axis=2)


def residuals(T: np.ndarray, p: np.ndarray, x: Params) -> np.ndarray:
    """Paper 002 Eq. 3 residuals ``T_i X p_i - q`` (N, 3) in the tracker frame, mm."""
    return _residuals(T, p @ x[0].T, x)


def _residuals(T: np.ndarray, pr: np.ndarray, x: Params) -> np.ndarray:
    """:func:`residuals` from ``pr = p @ R_X^T`` (computed once per iteration, shared with the Jacobian)."""
    y = pr + x[1]
    return (T[:, :3, :3] @ y[:, :, None])[:, :, 0] + T[:, :3, 3] - x[2]


def _jacobian(T: np.ndarray, pr: np.ndarray) -> np.ndarray:
    """d e_i / d (w, t_X, q) with ``R_X <- exp([w]) R_X``: ``[-R_i [R_X p_i]_x, R_i, -I]`` (N, 3, 9)."""
    R = T[:, :3, :3]
    J = np.empty((len(T), 3, 9))
    J[:, :, :3] = -R @ se3.hat(pr)
    J[:, :, 3:6] = R
    J[:, :, 6:] = -_EYE
    return J


def _info(T: np.ndarray, RR: np.ndarray, q: np.ndarray, noise: Noise) -> np.ndarray:
    """Inverse residual covariances (N, 3, 3) in the tracker frame (not for isotropic noise)."""
    S = RR @ noise.C @ np.swapaxes(RR, 1, 2)
    if noise.S is not None:
        G = pose_jacobian(T, q)
        S = S + G @ noise.S @ np.swapaxes(G, 1, 2)
    elif noise.s_r or noise.s_t:
        H = se3.hat(q - T[:, :3, 3])
        S = S + noise.s_r**2 * H @ np.swapaxes(H, 1, 2) + noise.s_t**2 * _EYE
    return np.linalg.inv(S)


def _median0(a: np.ndarray) -> np.ndarray:
    """``numpy.median(a, axis=0)`` of an (N, 3) array, bit for bit (the same selection and mean)."""
    n = len(a)
    h = n // 2
    if n % 2:
        return np.partition(a.T, h, axis=1)[:, h]
    s = np.partition(a.T, [h - 1, h], axis=1)
    return (s[:, h - 1] + s[:, h]) / 2


def _mad_norms(T: np.ndarray, RR: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unknown noise: ``(z, W, r)``, the per-frame residual norms in units of the noise sd, the weights.

    The residual is rotated into the camera frame (``r_i = RR_i^T e_i``), where camera-point noise has
    one fixed covariance, and each axis is divided by its robust spread (1.4826 MAD):
    ``W_i = RR_i diag(1/mad^2) RR_i^T``. Anisotropic triangulation noise (depth >> lateral) is then
    neither mistaken for outliers nor allowed to pull the fit (a feasible generalised least squares).
    """
    r = (np.swapaxes(RR, 1, 2) @ e[:, :, None])[:, :, 0]
    mad = 1.4826 * _median0(np.abs(r - _median0(r)))
    # fitted residuals are smaller than the noise: 9 parameters absorb 9 of the 3N degrees of freedom
    mad *= np.sqrt(3 * len(e) / max(3 * len(e) - 9, 1))
    mad = np.maximum(mad, 1e-12 * (1.0 + mad.max()))
    W = (RR / mad**2) @ np.swapaxes(RR, 1, 2)  # RR diag(1/mad^2) RR^T
    return np.sqrt(np.sum((r / mad) ** 2, axis=1)), W, r


def _robust_weights(s: np.ndarray, loss: str) -> np.ndarray:
    """IRLS weights of standardised per-frame residual norms ``s``."""
    u = s / _LOSS_C[loss]
    if loss == "huber":
        return np.where(u <= 1.0, 1.0, 1.0 / np.maximum(u, 1e-300))
    return 1.0 / (1.0 + u * u)


def _wcost(e: np.ndarray, W: np.ndarray | None, wts: np.ndarray) -> float:
    if W is None:
        return float(np.sum(wts * np.sum(e * e, axis=1)))
    return float(np.sum(wts * np.sum(e * (W @ e[:, :, None])[:, :, 0], axis=1)))


def _weights(
    T: np.ndarray, pr: np.ndarray, x: Params, noise: Noise, loss: str
) -> tuple[np.ndarray | None, np.ndarray, np.ndarray, float]:
    """``(W, e, robust weights, cost)`` at ``x``; ``W`` is None for isotropic noise (identity)."""
    e = _residuals(T, pr, x)
    n = len(e)
    if loss == "linear":
        W = None if noise.iso else _info(T, T[:, :3, :3] @ x[0], x[2], noise)
        wts = np.ones(n)
        return W, e, wts, _wcost(e, W, wts)
    RR = T[:, :3, :3] @ x[0]
    if noise.known:
        W = _info(T, RR, x[2], noise)
        We_e = np.sum(e * (W @ e[:, :, None])[:, :, 0], axis=1)  # the Mahalanobis norms squared
        wts = _robust_weights(np.sqrt(We_e), loss)
        return W, e, wts, float(np.sum(wts * We_e))
    z, W, _ = _mad_norms(T, RR, e)
    wts = _robust_weights(z, loss)
    return W, e, wts, _wcost(e, W, wts)


def _exp(w: np.ndarray) -> np.ndarray:
    th = float(np.sqrt(w @ w))
    a, b, c = w.tolist()  # Python floats: the same values, without an array scalar per entry
    K = np.array([[0.0, -c, b], [c, 0.0, -a], [-b, a, 0.0]])
    if th < 1e-8:
        return _EYE + K + 0.5 * K @ K
    return _EYE + np.sin(th) / th * K + (1.0 - np.cos(th)) / th**2 * K @ K


def _step(x: Params, d: np.ndarray) -> Params:
    Rx, tx, q = x
    return (_exp(d[:3]) @ Rx, tx + d[3:6], q + d[6:])


def _weight_gradient(T: np.ndarray, x: Params, W: np.ndarray, e: np.ndarray, noise: Noise) -> np.ndarray:
    """``(1/2) sum_i u_i^T (d V_i / d x) u_i`` (9,), ``u_i = W_i e_i``: the part of the cost's gradient that
    comes from the weights ``W_i = V_i^-1`` depending on ``(w, q)``.

    ``V_i = R_i M_i R_i^T + G_i S_i G_i^T`` with ``M_i = R_X C_i R_X^T``: ``R_X <- exp([d]) R_X`` gives
    ``(M_i y_i) x y_i`` (``y_i = R_i^T u_i``); ``q`` enters ``G_i`` and gives ``u_i x (R_i z_i)``, ``z_i``
    the rotation part of ``S_i G_i^T u_i``.
    """
    u = (W @ e[:, :, None])[:, :, 0]
    R = T[:, :3, :3]
    y = np.einsum("nji,nj->ni", R, u)
    M = x[0] @ noise.C @ x[0].T
    G = pose_jacobian(T, x[2])
    z = np.einsum("nij,nkj,nk->ni", cast(np.ndarray, noise.S)[:, :3], G, u)
    g = np.zeros(9)
    g[:3] = np.cross(np.einsum("nij,nj->ni", M, y), y).sum(0)
    g[6:] = np.cross(u, np.einsum("nij,nj->ni", R, z)).sum(0)
    return g


def _covariance(T: np.ndarray, p: np.ndarray, x: Params, noise: Noise) -> np.ndarray:
    """``pinv(sum J^T W J)`` (9, 9), scaled by the residual variance when the noise is unknown."""
    pr = p @ x[0].T
    J = _jacobian(T, pr)
    n = len(T)
    Jt = np.swapaxes(J, 1, 2)
    W = None if noise.iso else _info(T, T[:, :3, :3] @ x[0], x[2], noise)
    JtW = np.ascontiguousarray(Jt) if W is None else Jt @ W  # the layout decides BLAS's summation order
    F = np.swapaxes(JtW, 0, 1).reshape(9, 3 * n) @ J.reshape(3 * n, 9)
    cov = np.linalg.pinv(F)
    if not noise.known:
        cov = cov * _wcost(_residuals(T, pr, x), W, np.ones(n)) / max(3 * n - 9, 1)
    return cov


def lm(
    T: np.ndarray, p: np.ndarray, x: Params, noise: Noise, inl: np.ndarray, loss: str, max_iter: int
) -> tuple[Params, int, np.ndarray | None]:
    """IRLS Levenberg-Marquardt on SO(3) x R^6 over the frames ``inl``; ``(x, iterations, covariance)``.

    Weights: the inverse residual covariances ``(R_i R_X C_i R_X^T R_i^T + tracker terms)^-1`` with
    known noise; with unknown noise unit weights (linear loss) or the per-axis MAD scale of
    :func:`_mad_norms` (robust loss); a robust loss multiplies them by its IRLS weights. The robust
    stage only has to separate inliers from outliers, so it stops at 1e-5 rad / 1e-5 relative; the
    final least-squares stage stops at 1e-11 rad / 1e-10 relative. A step below the tolerance is
    applied without re-evaluating the cost.
    """
    Ti, pi = T[inl], p[inl]
    noise = Noise(noise.C[inl], noise.s_t, noise.s_r, noise.known) if noise.S is None else noise.subset(inl)
    exact = loss == "linear" and noise.S is not None  # the weights' own gradient (module docstring)
    tol_r, tol_t = (1e-11, 1e-10) if loss == "linear" else (1e-5, 1e-5)
    lam, n = 1e-6, len(Ti)
    for it in range(1, max_iter + 1):
        pr = pi @ x[0].T
        W, e, wts, cost = _weights(Ti, pr, x, noise, loss)
        J = _jacobian(Ti, pr)
        JtW = (
            np.swapaxes(J, 1, 2) * wts[:, None, None]
            if W is None
            else (np.swapaxes(J, 1, 2) @ W) * wts[:, None, None]
        )
        flat = np.swapaxes(JtW, 0, 1).reshape(9, 3 * n)
        H, g = flat @ J.reshape(3 * n, 9), flat @ e.reshape(-1)
        if exact:
            g = g - _weight_gradient(Ti, x, cast(np.ndarray, W), e, noise)
        scale = 1.0 + max(np.abs(x[1]).max(), np.abs(x[2]).max())
        while True:
            d = np.linalg.solve(H + lam * np.diag(np.diag(H)), -g)
            small = np.linalg.norm(d[:3]) < tol_r and np.linalg.norm(d[3:]) < tol_t * scale
            if small:
                x = _step(x, d)
                return x, it, (_covariance(Ti, pi, x, noise) if loss == "linear" else None)
            xn = _step(x, d)
            Wn = _info(Ti, Ti[:, :3, :3] @ xn[0], xn[2], noise) if exact else W
            if _wcost(residuals(Ti, pi, xn), Wn, wts) <= cost:
                lam = max(lam / 10.0, 1e-12)
                break
            lam *= 10.0
            if lam > 1e16:
                raise ConvergenceError(
                    "invariant-point LM could not decrease the cost; check the data for outliers"
                )
        x = xn
    if loss != "linear":
        # IRLS with a re-estimated scale need not converge (few frames); the robust stage only has to
        # classify the frames, and the final least-squares stage decides the estimate
        return x, max_iter, None
    raise ConvergenceError(f"invariant-point LM did not converge in {max_iter} iterations")


def flag(T: np.ndarray, p: np.ndarray, x: Params, noise: Noise, k: float) -> np.ndarray:
    """Inlier mask (N,): standardised residual <= k.

    Known noise: the Mahalanobis norm. Unknown noise: the per-axis MAD scale of the robust stage is
    noisy (about 25 % at 40 frames), so the scale used for flagging is re-estimated as the RMS of the
    camera-frame residuals of the frames within ``2 k`` MAD-units (degrees of freedom corrected), a more
    efficient estimate.
    """
    e = residuals(T, p, x)
    RR = T[:, :3, :3] @ x[0]
    if noise.known:
        W = _info(T, RR, x[2], noise)
        return np.sqrt(np.sum(e * (W @ e[:, :, None])[:, :, 0], axis=1)) <= k
    z, _, r = _mad_norms(T, RR, e)
    keep = z <= 2.0 * k
    m = int(keep.sum())
    sd = np.sqrt(np.sum(r[keep] ** 2, axis=0) / max(m - 3, 1))  # 9 parameters over 3 axes
    sd = np.maximum(sd, 1e-12 * (1.0 + sd.max()))
    return np.sqrt(np.sum((r / sd) ** 2, axis=1)) <= k
