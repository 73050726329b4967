r"""Recursive bearing-only filters: extended Kalman filter and pseudo-linear Kalman filter.

State :math:`x = (x, y)` for a stationary emitter (``motion="static"``, :math:`F = I`, the
paper) or :math:`x = (x, y, v_x, v_y)` for a constant-velocity emitter (``motion="cv"``).
Both filters are batched over Monte Carlo runs: means ``(B, n)``, covariances
``(B, n, n)``; one :meth:`update` processes the ``M`` bearings of a step sequentially
(sensor by sensor), each a scalar update in Joseph form

.. math::
    K = P H^T / (H P H^T + R), \quad x \leftarrow x + K\nu, \quad
    P \leftarrow (I - KH) P (I - KH)^T + K R K^T,

which keeps :math:`P` symmetric positive definite for any gain.

EKF: :math:`H = \nabla\phi_i = (-\Delta y, \Delta x, 0, 0)/r^2` at the current estimate,
wrapped innovation :math:`\nu = \mathrm{wrap}_\pi(\bar\phi_i - \phi_i(\hat x))`,
:math:`R = \sigma^2(\hat r_i)/N` (noise model at the current estimated range, N samples).

PLKF (pseudo-linear KF): the linear pseudo-measurement of :mod:`.pseudolinear`,
:math:`H = (\sin\bar\phi_i, -\cos\bar\phi_i, 0, 0)`, :math:`\nu = H(s_i - \hat x)`,
:math:`R = \hat r_i^2\sigma^2(\hat r_i)/N`. It needs no linearization about the estimate but
inherits the PLE's bias (:math:`H` is correlated with the pseudo-noise).

Scatter (optional, both filters): the scatter :math:`S_i` of a bearing's ``N`` samples is
:math:`\sigma^2(r_i)\chi^2_{N-1}`, so :math:`\log S_i = \log\sigma^2(r_i) + \epsilon`,
:math:`E\epsilon = \psi(\tfrac{N-1}2) + \log 2`, :math:`\mathrm{Var}\,\epsilon =
\psi'(\tfrac{N-1}2) \approx 2/(N-1)`: a scalar pseudo-measurement of the range with
:math:`H = (\partial_r\sigma^2/\sigma^2)\,(\Delta x, \Delta y)/r` (0 where the variance does
not depend on range). Its information :math:`(\partial_r\sigma^2/\sigma^2)^2/\psi' \approx
(N-1)\,h_i` is the scatter's share of the variance term of the FIM (DESIGN section 4).

Motion: ``static``: :math:`P \leftarrow P + q\,\Delta t\, I` (``process_noise`` q in
m^2/s; 0 is the paper's fixed emitter). ``cv``: :math:`F = [[I, \Delta t I], [0, I]]`,
white-noise acceleration :math:`Q = q [[\Delta t^3/3\, I, \Delta t^2/2\, I], [\Delta t^2/2\,
I, \Delta t\, I]]` (q in m^2/s^3), as Stone Soup's ``ConstantVelocity``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from functools import partial

import numpy as np

from ..core._validate import as_float_array, positive_int, positive_scalar
from ..core.noise import RangeDependentNoise
from ..errors import InputError
from ._common import check_noise
from .base import FilterState, RecursiveEstimator

MOTIONS = ("static", "cv")
#: implementations of :meth:`EKF.update`: compiled kernels (default) or the numpy reference
IMPLS = ("compiled", "numpy")

#: bit of :attr:`KalmanState.flags`: a bearing was skipped because the estimate was within
#: ``min_range`` of its sensor (the bearing and its Jacobian are undefined there)
FLAG_ON_SENSOR = 1
#: bit of :attr:`KalmanState.flags`: the posterior covariance lost positive definiteness to
#: rounding (dynamic range beyond float64, e.g. a 1e10 m^2 prior against microradian noise)
FLAG_NOT_PD = 2


@dataclass(frozen=True)
class KalmanState(FilterState):
    r""":class:`~.base.FilterState` with per-run diagnostics.

    Attributes
    ----------
    flags : ndarray of int, shape (B,)
        Bit field accumulated over updates (:data:`FLAG_ON_SENSOR`, :data:`FLAG_NOT_PD`).
    nis : ndarray, shape (B, M), optional
        Normalized innovation squared :math:`\nu^2 / S` of each bearing of the last
        :meth:`~_KalmanFilter.update` (sequential: bearing ``j`` against the state after
        bearings ``0..j-1``; the first linearization of an iterated update); NaN where a
        bearing was skipped. :math:`\chi^2_1` for a consistent filter and a working sensor
        (:mod:`aoaswarm.estimators.consistency`). None before the first update.
    """

    flags: np.ndarray | None = None
    nis: np.ndarray | None = None


def _state_dim(motion: str) -> int:
    return 2 if motion == "static" else 4


@dataclass(frozen=True)
class _KalmanFilter(RecursiveEstimator):
    motion: str = "static"
    process_noise: float = 0.0
    min_range: float = 1e-3
    #: ``"compiled"``: :meth:`update` runs the bit-identical kernels of :mod:`._ekf_kernel`
    #: where they apply (:meth:`_compiled`); ``"numpy"``: always the numpy reference
    impl: str = "compiled"

    #: linearizations per scalar update (1: plain EKF)
    _iterations = 1

    def __post_init__(self):
        if self.motion not in MOTIONS:
            raise InputError(f"`motion` must be one of {MOTIONS}, got {self.motion!r}")
        object.__setattr__(
            self,
            "process_noise",
            positive_scalar("process_noise", self.process_noise, allow_zero=True),
        )
        object.__setattr__(self, "min_range", positive_scalar("min_range", self.min_range))
        if self.impl not in IMPLS:
            raise InputError(f"`impl` must be one of {IMPLS}, got {self.impl!r}")

    @property
    def dim(self) -> int:
        """State dimension ``n`` (2 static, 4 constant velocity)."""
        return _state_dim(self.motion)

    # ------------------------------------------------------------------ interface
    def initialize(self, x0, P0) -> KalmanState:
        """State from a prior mean ``(B, n)`` or ``(n,)`` and covariance ``(B, n, n)`` or
        ``(n, n)`` (broadcast together). ``P0`` must be symmetric positive definite."""
        n = self.dim
        x = as_float_array("x0", x0, last_dims=(n,))
        P = as_float_array("P0", P0, last_dims=(n, n))
        if x.ndim > 2 or P.ndim > 3:
            raise InputError(
                f"`x0` must be (B, {n}) or ({n},) and `P0` (B, {n}, {n}) or ({n}, {n}); "
                f"got {x.shape} and {P.shape}"
            )
        B = max(x.shape[0] if x.ndim == 2 else 1, P.shape[0] if P.ndim == 3 else 1)
        try:
            x = np.array(np.broadcast_to(x, (B, n)))
            P = np.array(np.broadcast_to(P, (B, n, n)))
        except ValueError as exc:
            raise InputError(f"batch sizes of `x0` {x.shape} and `P0` {P.shape} differ") from exc
        if not np.allclose(P, np.swapaxes(P, -1, -2), rtol=1e-9, atol=0.0):
            raise InputError("`P0` must be symmetric")
        try:
            np.linalg.cholesky(P)
        except np.linalg.LinAlgError:
            raise InputError("`P0` must be positive definite") from None
        return KalmanState(x=x, P=P, flags=np.zeros(B, dtype=np.int64))

    def predict(self, state: FilterState, dt: float) -> KalmanState:
        """Time update over ``dt`` seconds (``dt >= 0``)."""
        dt = positive_scalar("dt", dt, allow_zero=True)
        x, P, flags = self._unpack(state)
        q = self.process_noise
        if self.motion == "static":
            if q > 0.0:
                P = P + (q * dt) * np.eye(2)
            return KalmanState(x=x, P=P, flags=flags)
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        x = x @ F.T
        P = F @ P @ F.T
        if q > 0.0:
            Q = np.zeros((4, 4))
            Q[0, 0] = Q[1, 1] = q * dt**3 / 3.0
            Q[2, 2] = Q[3, 3] = q * dt
            Q[0, 2] = Q[2, 0] = Q[1, 3] = Q[3, 1] = q * dt**2 / 2.0
            P = P + Q
        return KalmanState(x=x, P=P, flags=flags)

    def update(
        self, state: FilterState, sensors, bearings, noise, *, samples=1, mask=None, scatter=None
    ) -> KalmanState:
        r"""Sequential scalar updates with the bearings of one step.

        Parameters
        ----------
        state : FilterState
            Prior, ``x (B, n)``, ``P (B, n, n)``.
        sensors : array_like, shape (B, M, 2) or (M, 2)
            Sensor positions [m] at the measurement time.
        bearings : array_like, shape (B, M) or (M,)
            Mean bearings [rad]. NaN is allowed only where ``mask`` is False.
        noise : NoiseModel
            Per-sample bearing variance; ``R`` uses it at the current estimated range.
        samples : int
            ``N``, samples averaged into each bearing (``R`` is divided by it).
        mask : array_like of bool, shape (B, M), optional
            Bearings received; False skips that sensor's update (lost or delayed message).
        scatter : array_like, shape (B, M) or (M,), optional
            Scatter :math:`S_i` of each bearing's ``N`` samples [rad^2]: after the bearings,
            one scalar update per sensor with the pseudo-measurement :math:`\log S_i`
            (module docstring, "scatter"); needs ``samples >= 2``. Entries that are 0 or
            masked are skipped.

        Returns
        -------
        KalmanState
            Posterior; runs where a bearing was skipped because the estimate was on the
            sensor carry :data:`FLAG_ON_SENSOR` in ``flags``, runs whose covariance lost
            positive definiteness to rounding :data:`FLAG_NOT_PD`. Never NaN for finite
            input.
        """
        check_noise(noise)
        n = positive_int("samples", samples)
        x, P, flags = self._unpack(state)
        B = x.shape[0]
        s, z, m = _check_measurements(sensors, bearings, mask, B)
        log_s = None
        if scatter is not None:
            if n < 2:
                raise InputError("`scatter` needs `samples` >= 2 (one sample has no scatter)")
            log_s, m_s = _check_scatter(scatter, m)
            c_mean, r_log = _log_chi2_moments(n - 1)
        # batch-last working layout: x (n, B), P (n, n, B) make every slice contiguous
        xt = np.array(x.T, order="C")
        Pt = np.array(np.moveaxis(P, 0, -1), order="C")
        cz, sz = np.cos(z), np.sin(z)
        nis = np.full((B, s.shape[1]), np.nan)
        if self._compiled(noise):
            flags = _compiled_updates(xt, Pt, s, z, m, cz, sz, noise, n, nis, flags, self)
            if log_s is not None:
                _compiled_scatter(xt, Pt, s, log_s, m_s, noise, c_mean, r_log, self)
            return self._posterior(xt, Pt, flags, nis)
        for j in range(s.shape[1]):
            lin = partial(self._linearize, s=s[:, j], cz=cz[:, j], sz=sz[:, j], noise=noise, n=n)
            xt, Pt, ok = self._scalar_update(xt, Pt, lin, m[:, j], nis=nis[:, j])
            flags = flags | np.where(m[:, j] & ~ok, FLAG_ON_SENSOR, 0)
        if log_s is not None:
            for j in range(s.shape[1]):
                lin = partial(
                    self._linearize_scatter,
                    s=s[:, j],
                    log_s=log_s[:, j],
                    noise=noise,
                    c_mean=c_mean,
                    r_log=r_log,
                )
                xt, Pt, _ = self._scalar_update(xt, Pt, lin, m_s[:, j])
        return self._posterior(xt, Pt, flags, nis)

    def _posterior(self, xt, Pt, flags, nis):
        x = np.ascontiguousarray(xt.T)
        P = np.ascontiguousarray(np.moveaxis(Pt, -1, 0))
        flags = flags | np.where(_not_pd(P), FLAG_NOT_PD, 0)
        return KalmanState(x=x, P=P, flags=flags, nis=nis)

    def _compiled(self, noise) -> bool:
        """Whether :meth:`update` runs the compiled kernels (:mod:`._ekf_kernel`): the EKF
        with one linearization, the paper's noise model and ``impl="compiled"``."""
        return (
            self.impl == "compiled"
            and self._iterations == 1
            and type(self) is EKF
            and type(noise) is RangeDependentNoise
        )

    def _scalar_update(self, xt, Pt, linearize, m, nis=None):
        r"""One scalar update (``self._iterations`` linearizations), Joseph form.

        ``xt (n, B)``, ``Pt (n, n, B)``; ``linearize(x) -> h0, h1, nu, R, ok`` (position
        Jacobian, innovation, variance, usable), ``m (B,)`` the rows to update; ``nis (B,)``
        (optional, written in place): :math:`\nu^2/S` of the first linearization where used.
        """
        xp, xi = xt, xt
        for it in range(self._iterations):
            h0, h1, nu, R, ok = linearize(xi)
            use = m & ok
            pht = Pt[:, 0] * h0 + Pt[:, 1] * h1  # P H^T, (n, B)
            S = h0 * pht[0] + h1 * pht[1] + R
            if nis is not None and it == 0:
                nis[:] = np.where(use, nu * nu / S, np.nan)
            K = pht * (use / S)
            if xi is not xp:  # iterated EKF: innovation relinearized about xi
                nu = nu - (h0 * (xp[0] - xi[0]) + h1 * (xp[1] - xi[1]))
            xi = xp + K * nu
        # Joseph form (I - K H) P (I - K H)^T + K R K^T, evaluated as the two products
        # T = (I - K H) P = P - K (P H^T)^T and T (I - K H)^T = T - (T H^T) K^T
        T = Pt - K[:, None] * pht[None, :]
        th = T[:, 0] * h0 + T[:, 1] * h1
        Pt = T - th[:, None] * K[None, :] + (R * K)[:, None] * K[None, :]
        Pt = 0.5 * (Pt + Pt.transpose(1, 0, 2))
        return xi, Pt, ok

    def _linearize_scatter(self, x, s, log_s, noise, c_mean, r_log):
        """Scatter pseudo-measurement about ``x (n, B)``: ``log S = log sigma^2(r) + c``."""
        dx = x[0] - s[:, 0]
        dy = x[1] - s[:, 1]
        r2 = dx * dx + dy * dy
        ok = r2 >= self.min_range * self.min_range
        r = np.sqrt(np.maximum(r2, self.min_range * self.min_range))
        var = noise.variance(r)
        g = noise.dvariance_dr(r) / (var * r)  # d log sigma^2 / dr, over r
        nu = log_s - (np.log(var) + c_mean)
        return g * dx, g * dy, nu, np.full(r.shape, r_log), ok

    # ------------------------------------------------------------------ internals
    def _unpack(self, state):
        if not isinstance(state, FilterState):
            raise InputError(f"`state` must be a FilterState, got {type(state).__name__}")
        x, P = np.asarray(state.x, dtype=np.float64), np.asarray(state.P, dtype=np.float64)
        n = self.dim
        if x.ndim != 2 or x.shape[1] != n or P.shape != (x.shape[0], n, n):
            raise InputError(
                f"`state` must hold x (B, {n}) and P (B, {n}, {n}) for motion={self.motion!r}; "
                f"got {x.shape} and {P.shape}"
            )
        flags = getattr(state, "flags", None)
        if flags is None:
            flags = np.zeros(x.shape[0], dtype=np.int64)
        return x, P, flags

    def _linearize(self, x, s, cz, sz, noise, n):  # pragma: no cover - interface
        """``x (n, B)``, sensor ``s (B, 2)`` -> ``h0, h1, nu, R, ok``, each ``(B,)``."""
        raise NotImplementedError


def _not_pd(P):
    """Rows of ``P (B, n, n)`` (symmetric) that are not numerically positive definite."""
    if P.shape[-1] == 2:
        return ~((P[:, 0, 0] > 0) & (P[:, 0, 0] * P[:, 1, 1] - P[:, 0, 1] ** 2 > 0))
    try:
        np.linalg.cholesky(P)
        return np.zeros(P.shape[0], dtype=bool)
    except np.linalg.LinAlgError:
        return ~(np.linalg.eigvalsh(P)[:, 0] > 0)


def _kernel_params(flt, noise) -> np.ndarray:
    """``[min_range**2, r0, beta, floor, 2 beta]`` of :mod:`._ekf_kernel`, as the reference
    forms them."""
    return np.array(
        [flt.min_range * flt.min_range, noise.r0, noise.beta, noise.floor, 2.0 * noise.beta]
    )


def _compiled_updates(xt, Pt, s, z, m, cz, sz, noise, n, nis, flags, flt):
    """The bearings' scalar updates by the compiled kernels (in place); returns ``flags``."""
    from . import _ekf_kernel as kern

    B = xt.shape[1]
    prm = _kernel_params(flt, noise)
    num, den, ok = np.empty(B), np.empty(B), np.empty(B, dtype=bool)
    for j in range(s.shape[1]):
        kern.bearing_pre(xt, s, cz, sz, j, num, den)
        nu = np.arctan2(num, den)  # wrap(z - phi(x)), numpy's as in EKF._linearize
        kern.bearing_post(xt, Pt, s, m, j, nu, prm, float(n), nis, ok)
        flags = flags | np.where(m[:, j] & ~ok, FLAG_ON_SENSOR, 0)
    return flags


def _compiled_scatter(xt, Pt, s, log_s, m_s, noise, c_mean, r_log, flt):
    """The scatters' scalar updates by the compiled kernels (in place)."""
    from . import _ekf_kernel as kern

    prm = _kernel_params(flt, noise)
    var = np.empty(xt.shape[1])
    for j in range(s.shape[1]):
        kern.scatter_pre(xt, s, j, prm, var)
        kern.scatter_post(xt, Pt, s, log_s, m_s, j, np.log(var), prm, c_mean, r_log)


@functools.lru_cache(maxsize=64)
def _log_chi2_moments(k: int) -> tuple[float, float]:
    r"""Mean and variance of :math:`\log\chi^2_k`: :math:`\psi(k/2) + \log 2` and
    :math:`\psi'(k/2)`."""
    from scipy.special import digamma, polygamma

    return float(digamma(0.5 * k) + np.log(2.0)), float(polygamma(1, 0.5 * k))


def _check_scatter(scatter, m):
    """``log S (B, M)`` (0 where unused) and the mask of usable scatters."""
    B, M = m.shape
    a = np.asarray(scatter, dtype=np.float64)
    if a.ndim == 1:
        a = a[None]
    if a.ndim != 2 or a.shape[1] != M or a.shape[0] not in (1, B):
        raise InputError(f"`scatter` must have shape ({B}, {M}) or ({M},), got {a.shape}")
    a = np.broadcast_to(a, (B, M))
    if not np.all(~m | (np.isfinite(a) & (a >= 0))):  # finite and >= 0 where m
        raise InputError("`scatter` must be finite and non-negative where `mask` is True")
    use = m & (a > 0)
    return np.log(np.where(use, a, 1.0)), use


def _check_measurements(sensors, bearings, mask, B):
    s = as_float_array("sensors", sensors, last_dims=(-1, 2))
    if s.ndim == 2:
        s = s[None]
    if s.ndim != 3 or s.shape[0] not in (1, B):
        raise InputError(f"`sensors` must have shape ({B}, M, 2) or (M, 2), got {s.shape}")
    M = s.shape[1]
    z = np.asarray(bearings, dtype=np.float64)
    if z.ndim == 1:
        z = z[None]
    if z.ndim != 2 or z.shape[1] != M or z.shape[0] not in (1, B):
        raise InputError(f"`bearings` must have shape ({B}, {M}) or ({M},), got {z.shape}")
    z = np.broadcast_to(z, (B, M))
    if mask is None:
        m = np.ones((B, M), dtype=bool)
    else:
        m = np.asarray(mask)
        if m.dtype != bool:
            raise InputError(f"`mask` must be boolean, got dtype {m.dtype}")
        if m.ndim == 1:
            m = m[None]
        if m.ndim != 2 or m.shape[1] != M or m.shape[0] not in (1, B):
            raise InputError(f"`mask` must have shape ({B}, {M}), got {m.shape}")
        m = np.broadcast_to(m, (B, M))
    if not np.all(np.isfinite(z) | ~m):
        raise InputError("`bearings` contains NaN or inf where `mask` is True")
    z = np.where(m, z, 0.0)
    return np.broadcast_to(s, (B, M, 2)), z, m


@dataclass(frozen=True)
class EKF(_KalmanFilter):
    """Bearing-only extended Kalman filter (module docstring).

    Parameters
    ----------
    motion : {"static", "cv"}
        Stationary emitter (state ``(x, y)``) or constant velocity (``(x, y, vx, vy)``).
    process_noise : float
        ``q`` of the motion model (0: deterministic).
    min_range : float
        Estimated ranges [m] below which a bearing is skipped and flagged.
    iterations : int
        Linearizations per scalar update: 1 is the EKF; more gives the iterated EKF (the
        innovation :math:`\nu - H_i(x^- - x_i)` and gain relinearized about the latest
        iterate :math:`x_i`), which copes better with a prior whose range is far off.
    """

    iterations: int = 1

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "iterations", positive_int("iterations", self.iterations))

    @property
    def _iterations(self) -> int:
        return self.iterations

    def _linearize(self, x, s, cz, sz, noise, n):
        dx = x[0] - s[:, 0]
        dy = x[1] - s[:, 1]
        r2 = dx * dx + dy * dy
        ok = r2 >= self.min_range * self.min_range
        r2 = np.maximum(r2, self.min_range * self.min_range)
        nu = np.arctan2(sz * dx - cz * dy, cz * dx + sz * dy)  # wrap(z - phi(x))
        R = noise.variance(np.sqrt(r2)) / n
        return -dy / r2, dx / r2, nu, R, ok


@dataclass(frozen=True)
class PLKF(_KalmanFilter):
    """Pseudo-linear Kalman filter (module docstring); same interface as :class:`EKF`."""

    def _linearize(self, x, s, cz, sz, noise, n):
        dx = x[0] - s[:, 0]
        dy = x[1] - s[:, 1]
        r2 = np.maximum(dx * dx + dy * dy, self.min_range * self.min_range)
        nu = -(sz * dx - cz * dy)  # H (s - x)
        R = r2 * noise.variance(np.sqrt(r2)) / n
        return sz, -cz, nu, R, np.ones(x.shape[1], dtype=bool)


def nees(state: FilterState, truth) -> np.ndarray:
    r"""Normalized estimation error squared :math:`(x - \hat x)^T P^{-1} (x - \hat x)`, ``(B,)``.

    ``truth`` has the state's shape ``(B, n)`` (or ``(n,)``), or ``(B, 2)`` / ``(2,)`` to score
    the position block only.
    """
    t = as_float_array("truth", truth, last_dims=(-1,))
    x, P = np.asarray(state.x), np.asarray(state.P)
    k = t.shape[-1]
    if k not in (2, x.shape[-1]):
        raise InputError(f"`truth` must have {x.shape[-1]} or 2 components, got {t.shape}")
    e = np.broadcast_to(t, (x.shape[0], k)) - x[:, :k]
    return np.einsum("bi,bi->b", e, np.linalg.solve(P[:, :k, :k], e[..., None])[..., 0])
