r"""Batched maximum-likelihood emitter estimation (Levenberg-Marquardt / Fisher scoring).

Two likelihoods of the per-step bearing statistics (see :mod:`.measurement`):

``model="bearing"``: mean bearings :math:`\bar\phi_i \sim \mathcal N(\phi_i(x),
\sigma^2(\hat r_i)/N)` with the variance evaluated at the current estimate and held fixed
during each step (iteratively re-weighted least squares). The fixed point solves
:math:`\sum_i w_i(\hat x)\,\mathrm{wrap}(\bar\phi_i - \phi_i(\hat x))\nabla\phi_i = 0`; its
asymptotic covariance is the CRLB *without* the variance term,
``fisher.crlb(..., samples=N, variance_term=False)``.

``model="full"``: the exact likelihood of the sufficient statistics, mean and scatter
:math:`S_i \sim \sigma_i^2\chi^2_{N-1}`, with :math:`\sigma_i^2 = \sigma^2(r_i(x))`:

.. math::
    -\log L(x) = \sum_i \frac{N(\bar\phi_i - \phi_i)^2 + S_i}{2\sigma_i^2}
                + \frac N2 \log\sigma_i^2 + \text{const},

which equals the likelihood of all :math:`N` raw samples. Its Fisher information is exact,
not only asymptotic: the mean contributes :math:`N g_i u_iu_i^T + \tfrac12
(\sigma_i^{2\prime}/\sigma_i^2)^2 v_iv_i^T` (its own variance :math:`\sigma_i^2/N` depends
on range too) and the scatter :math:`\tfrac{N-1}{2}(\sigma_i^{2\prime}/\sigma_i^2)^2
v_iv_i^T` (Gamma shape :math:`(N-1)/2`), together :math:`N g_i u_iu_i^T + N h_i v_iv_i^T`
with :math:`h_i = \tfrac12(\sigma_i^{2\prime}/\sigma_i^2)^2`, i.e. exactly
``fisher.fim(..., samples=N, variance_term=True)``. (Dropping the mean's own
:math:`\log\sigma^2` term would leave :math:`(N-1)h_i`, a relative loss of :math:`1/N` of
the variance information.) ML on this model reaches ``fisher.crlb(..., samples=N,
variance_term=True)`` asymptotically.

Both solvers iterate :math:`x \leftarrow x + (F + \lambda\,\mathrm{diag} F)^{-1} g` with
:math:`F` the Fisher information at :math:`x` and :math:`g` the (negative) gradient; a step
is accepted only if it lowers the objective (else :math:`\lambda` grows tenfold) and no
step exceeds half the mean range to the sensors (trust region), so a poor start cannot
diverge; starts within 1 m of a sensor are first moved off it, onto that sensor's measured
bearing ray. Convergence: Newton decrement :math:`\sqrt{g^TF^{-1}g}` (the undamped step in
standard deviations) below ``tol``, or a rejected damped step shorter than ``tol`` in the
Fisher metric: where the optimum lies on a kink of the variance model (a sensor's range
at ``r0`` of :class:`~aoaswarm.core.noise.RangeDependentNoise`, common once the UAVs circle
at ``R_l = r0``) the gradient jumps and the decrement never vanishes; the solve then stops
within about 0.01 standard deviations of the minimum (measured against Nelder-Mead).

Only the rows still iterating are evaluated, in row blocks that fit the CPU cache; each
row's iterates depend on that row alone (bit-identical in any batch).
"""

from __future__ import annotations

import numpy as np

from ..core._validate import positive_int, positive_scalar
from ..errors import InputError
from ._common import (
    CONVERGED,
    DEGENERATE,
    MAX_ITER,
    check_inputs,
    check_noise,
    check_per_bearing,
    check_point,
    check_samples,
    covariance,
    message,
    offsets,
    residuals,
    solve_sym,
    sym,
)
from .base import EstimateResult
from .pseudolinear import bc_ple

MODELS = ("bearing", "full")

_LAMBDA0, _LAMBDA_MIN, _LAMBDA_MAX = 1e-3, 1e-12, 1e16
#: steps shorter than this (in standard deviations) are accepted without a cost decrease
#: (the objective cannot resolve them in floating point; Gauss-Newton is exact there)
_TINY_STEP = 1e-4
#: longest step, as a fraction of the mean range from the iterate to the sensors
_STEP_RATIO = 0.5
#: elements (rows x bearings) evaluated at once (cache blocking, about 256 KiB per array)
_BLOCK = 1 << 15


class _Problem:
    """Objective, gradient and Fisher information of one model on flattened inputs."""

    def __init__(self, s, z, noise, n, model, scatter, mask=None):
        self.s, self.noise, self.n, self.model = s, noise, n, model
        self.cz, self.sz = np.cos(z), np.sin(z)
        self.scatter = scatter
        #: 1 for bearings used, 0 for masked ones (None: all used)
        self.m = None if mask is None else mask.astype(np.float64)

    def _use(self, v):
        return v if self.m is None else v * self.m

    def _geometry(self, x):
        dx, dy, r2, _ = offsets(x, self.s)
        r = np.sqrt(r2)
        return dx, dy, r2, r, residuals(self.cz, self.sz, dx, dy), self.noise.variance(r)

    def linearize(self, x):
        """Cost ``(B,)``, descent right-hand side ``g (B, 2)``, information ``(a, b, c)`` and
        the weights that the bearing model holds fixed during the step (``"full"``: None)."""
        return self.linearize_ext(x)[:4]

    def _blocks(self):
        """Row blocks of about :data:`_BLOCK` elements: the temporaries of one block stay in
        the CPU cache (twice as fast as whole-batch passes for long histories)."""
        B, M = self.s.shape[:2]
        rows = max(1, _BLOCK // max(M, 1))
        if rows >= B:
            return None
        return [slice(i, min(i + rows, B)) for i in range(0, B, rows)]

    def linearize_ext(self, x):
        """:meth:`linearize` and the mean range from ``x`` to the sensors (>= 1 m)."""
        blocks = self._blocks()
        if blocks is None:
            return self._linearize(x)
        B = x.shape[0]
        cost, g, F, mean_r = np.empty(B), np.empty((2, B)), np.empty((3, B)), np.empty(B)
        w = np.empty(self.s.shape[:2]) if self.model == "bearing" else None
        for sl in blocks:
            c_, g_, F_, w_, m_ = self.take(sl)._linearize(x[sl])
            cost[sl], g[:, sl], F[:, sl], mean_r[sl] = c_, g_, F_, m_
            if w is not None:
                w[sl] = w_
        return cost, (g[0], g[1]), (F[0], F[1], F[2]), w, mean_r

    def cost(self, x, w):
        """Objective ``(B,)`` at ``x``; the bearing model with the weights ``w`` held fixed."""
        blocks = self._blocks()
        if blocks is None:
            return self._cost(x, w)
        out = np.empty(x.shape[0])
        for sl in blocks:
            out[sl] = self.take(sl)._cost(x[sl], None if w is None else w[sl])
        return out

    def _linearize(self, x):
        dx, dy, r2, r, e, var = self._geometry(x)
        n = self.n
        iv = 1.0 / var
        w = self._use(n * iv)  # inverse variance of the mean bearing
        # gradient of phi: (-dy, dx) / r^2; f = w / r^2, fr = w / r^4
        f = w / r2
        fe = f * e
        gx = -(fe * dy).sum(-1)
        gy = (fe * dx).sum(-1)
        fr = f / r2
        dxx, dyy, dxy = dx * dx, dy * dy, dx * dy
        mean_r = np.maximum(r.mean(-1), 1.0)
        if self.model == "bearing":
            a = (fr * dyy).sum(-1)
            b = -(fr * dxy).sum(-1)
            c = (fr * dxx).sum(-1)
            return (w * e * e).sum(-1), (gx, gy), (a, b, c), w, mean_r
        rho = self.noise.dvariance_dr(r) * iv  # d log sigma^2 / dr
        qiv = (n * e * e + self.scatter) * iv
        cost = self._use(0.5 * qiv + (0.5 * n) * np.log(var)).sum(-1)
        coef = self._use((0.5 * n) * rho * (1.0 - qiv / n) / r)  # times (dx, dy) = r v
        gx = gx - (coef * dx).sum(-1)
        gy = gy - (coef * dy).sum(-1)
        hv = self._use((0.5 * n) * rho * rho / r2)
        a = (fr * dyy + hv * dxx).sum(-1)
        b = ((hv - fr) * dxy).sum(-1)
        c = (fr * dxx + hv * dyy).sum(-1)
        return cost, (gx, gy), (a, b, c), None, mean_r

    def _cost(self, x, w):
        if self.model == "bearing":
            dx, dy, _, _ = offsets(x, self.s)
            e = residuals(self.cz, self.sz, dx, dy)
            return (w * e * e).sum(-1)
        _, _, _, _, e, var = self._geometry(x)
        q = self.n * e * e + self.scatter
        return self._use(0.5 * q / var + (0.5 * self.n) * np.log(var)).sum(-1)

    def mean_range(self, x):
        _, _, r2, _ = offsets(x, self.s)
        return np.maximum(np.sqrt(r2).mean(-1), 1.0)

    def information(self, x):
        return self.linearize(x)[2]

    def take(self, rows) -> _Problem:
        """The same problem on a subset of the batch rows (index or boolean mask)."""
        sub = _Problem.__new__(_Problem)
        sub.noise, sub.n, sub.model = self.noise, self.n, self.model
        sub.s, sub.cz, sub.sz = self.s[rows], self.cz[rows], self.sz[rows]
        sub.scatter = None if self.scatter is None else self.scatter[rows]
        sub.m = None if self.m is None else self.m[rows]
        return sub


def ml(
    sensors,
    bearings,
    *,
    noise,
    samples=1,
    x0=None,
    model="bearing",
    scatter=None,
    mask=None,
    max_iter=100,
    tol=1e-6,
) -> EstimateResult:
    r"""Maximum-likelihood emitter position from (mean) bearings, batched.

    Parameters
    ----------
    sensors : array_like, shape (..., M, 2)
        Sensor positions [m]; the sensors of many steps may be stacked along ``M``.
    bearings : array_like, shape (..., M)
        Mean bearings [rad] of ``samples`` samples each.
    noise : NoiseModel
        Per-sample variance :math:`\sigma^2(r)`.
    samples : int
        ``N``, samples averaged into each bearing.
    x0 : array_like, shape (..., 2), optional
        Start; default the bias-compensated PLE (:func:`~.bc_ple`).
    model : {"bearing", "full"}
        Likelihood (module docstring). ``"full"`` needs ``scatter``.
    scatter : array_like, shape (..., M), optional
        Sum of squared deviations of each bearing's samples [rad^2] (``model="full"``;
        ignored by ``"bearing"``).
    mask : array_like of bool, shape (..., M), optional
        Bearings to use; False drops a bearing (lost message) from every sum, and its
        ``bearings`` / ``scatter`` entries may then be NaN. Rows with fewer than two usable
        bearings are degenerate for the bearing model.
    max_iter : int
        Iteration limit (each iteration evaluates one damped step).
    tol : float
        Convergence threshold on the Newton decrement (standard deviations).

    Returns
    -------
    EstimateResult
        ``cov`` is the inverse Fisher information of the chosen model at ``x`` (``inf``
        where singular). ``status``: 0 converged, 1 iteration limit, 2 singular
        information (collinear geometry, one sensor) — ``x`` is then the last finite
        iterate, never NaN.

    Notes
    -----
    The ``"full"`` likelihood has spurious local minima far beyond the sensors, where
    :math:`\sigma(r)` is so large (about a radian) that the bearings carry no information;
    a local search started there stays there. The default start (the better of BC-PLE and
    the moment start) avoids them in every geometry tested; a user ``x0`` should be within
    a few standard deviations of the emitter (e.g. the previous estimate).
    """
    noise = check_noise(noise)
    n = check_samples(samples)
    if model not in MODELS:
        raise InputError(f"`model` must be one of {MODELS}, got {model!r}")
    max_iter = positive_int("max_iter", max_iter)
    tol = positive_scalar("tol", tol)
    m = None
    if mask is not None:
        m = np.asarray(mask)
        if m.dtype != bool:
            raise InputError(f"`mask` must be boolean, got dtype {m.dtype}")
        try:
            bearings = np.where(m, np.asarray(bearings, dtype=np.float64), 0.0)
            if scatter is not None:
                scatter = np.where(m, np.asarray(scatter, dtype=np.float64), 0.0)
        except ValueError as exc:
            raise InputError(f"`mask` of shape {m.shape} does not match `bearings`") from exc
    batch, s, z = check_inputs(sensors, bearings)
    if m is not None:
        if m.shape[-1:] != (s.shape[1],):
            raise InputError(f"`mask` must have shape (..., {s.shape[1]}), got {m.shape}")
        m = np.broadcast_to(m, (*batch, s.shape[1])).reshape(-1, s.shape[1])
    sc = None
    if model == "full":
        if scatter is None:
            raise InputError('`scatter` is required with model="full"')
        sc = check_per_bearing("scatter", scatter, batch, s.shape[1])
    prob = _Problem(s, z, noise, n, model, sc, m)
    if x0 is None:
        w = None if m is None else m.astype(np.float64)
        x = bc_ple(s, z, noise=noise, samples=n, weights=w).x.reshape(-1, 2)
        if model == "full":
            x = _better_start(prob, x)
    else:
        x = check_point("x0", x0, batch)
    x = _off_sensors(prob, x)
    x, status, n_iter, J = _solve(prob, x, max_iter, tol)
    cov = covariance(J)
    return EstimateResult(
        x=x.reshape(*batch, 2),
        cov=cov.reshape(*batch, 2, 2),
        success=(status == CONVERGED).reshape(batch),
        status=status.reshape(batch),
        message=message(status),
        n_iter=n_iter.reshape(batch),
    )


def _variance_ranges(noise, var):
    """Invert ``noise.variance`` (assumed non-decreasing in range) on a log grid.

    Returns the ranges ``(B, M)`` at which the per-sample variance equals ``var``, or None
    when the model's variance does not depend on range.
    """
    rg = np.geomspace(1e-2, 1e8, 401)
    vg = np.maximum.accumulate(np.asarray(noise.variance(rg), dtype=np.float64))
    keep = np.r_[np.diff(vg) > 0, True]  # last point of every flat run
    if np.count_nonzero(keep) < 2:
        return None
    return np.interp(var, vg[keep], rg[keep])


def _better_start(prob: _Problem, x):
    r"""For ``model="full"``: also try the moment start
    :math:`\operatorname{mean}_i [s_i + \hat r_i(\cos\bar\phi_i, \sin\bar\phi_i)]`, with
    :math:`\hat r_i` the range at which :math:`\sigma^2(r) = S_i/(N-1)`, and keep, per batch
    element, whichever start has the lower objective. This is what lets ``"full"`` find the
    range from the variance when the bearings alone barely fix it (nearly parallel lines)."""
    if prob.n < 2:
        return x
    r = _variance_ranges(prob.noise, prob.scatter / (prob.n - 1))
    if r is None:
        return x
    pts = prob.s + r[..., None] * np.stack([prob.cz, prob.sz], axis=-1)
    if prob.m is None:
        xm = pts.mean(axis=1)
    else:
        cnt = prob.m.sum(-1)
        xm = (pts * prob.m[..., None]).sum(1) / np.maximum(cnt, 1.0)[:, None]
        xm = np.where(cnt[:, None] > 0, xm, x)
    use = prob.cost(xm, None) < prob.cost(x, None)
    return np.where(use[:, None], xm, x)


def _off_sensors(prob: _Problem, x):
    """Move starts lying within 1 m of a sensor onto that sensor's measured bearing ray, at
    1 % of the sensors' mean distance (>= 1 m): on the sensor the bearing is undefined and
    the objective is singular, a point no local search could leave."""
    _, _, r2, _ = offsets(x, prob.s)
    if prob.m is not None:
        r2 = np.where(prob.m > 0, r2, np.inf)
    near = r2 < 1.0
    if not near.any():
        return x
    x = x.copy()
    for b in np.flatnonzero(near.any(axis=1)):
        j = int(np.argmin(r2[b]))
        sj = prob.s[b, j]
        rho = max(1.0, 0.01 * float(np.linalg.norm(prob.s[b] - sj, axis=-1).mean()))
        x[b] = sj + rho * np.array([prob.cz[b, j], prob.sz[b, j]])
    return x


def _solve(prob: _Problem, x, max_iter: int, tol: float):
    """Damped Fisher scoring of every row; only the rows still iterating are evaluated.

    Returns ``x``, ``status``, ``n_iter`` and the Fisher information ``(B, 2, 2)`` at ``x``
    (from the last linearization where ``x`` has not moved since).

    Converged: Newton decrement below ``tol``, or a damped step shorter than ``tol`` (in
    the Fisher metric) that does not lower the objective -- no move along the damped path
    longer than ``tol`` standard deviations improves, e.g. at a kink of the objective
    where the variance model changes slope (``r = r0`` of the range-dependent noise), where
    the gradient never vanishes. Each row's iterates depend on that row alone.
    """
    B = x.shape[0]
    x = x.copy()
    start = x.copy()
    lam = np.full(B, _LAMBDA0)
    status = np.full(B, MAX_ITER)
    n_iter = np.zeros(B, dtype=int)
    info = np.empty((3, B))  # Fisher information at x, where `fresh`
    fresh = np.zeros(B, dtype=bool)
    idx = np.arange(B)  # rows still iterating
    sub = prob
    for _ in range(max_iter + 1):
        xs = x[idx]
        cost, (gx, gy), (a, b, c), w, mean_r = sub.linearize_ext(xs)
        info[:, idx] = a, b, c
        fresh[idx] = True
        ux, uy, sing = solve_sym(a, b, c, gx, gy)
        dec2 = gx * ux + gy * uy
        done = ~sing & (dec2 < tol * tol)
        status[idx[sing]] = DEGENERATE
        status[idx[done]] = CONVERGED
        keep = ~(sing | done) & (n_iter[idx] < max_iter)
        if not keep.any():
            break
        if not keep.all():
            idx, sub, xs = idx[keep], sub.take(keep), xs[keep]
            cost, gx, gy, a, b, c, dec2, mean_r = (
                v[keep] for v in (cost, gx, gy, a, b, c, dec2, mean_r)
            )
            w = None if w is None else w[keep]
        # damped step (Marquardt scaling)
        lr = lam[idx]
        sx, sy, _ = solve_sym(a * (1.0 + lr), b, c * (1.0 + lr), gx, gy)
        # trust region: no step longer than the mean range from x to the sensors, so a
        # start behind the sensors cannot be thrown towards infinity by one linearization
        length = np.hypot(sx, sy)
        scale = np.minimum(1.0, _STEP_RATIO * mean_r / np.maximum(length, 1e-300))
        sx, sy = sx * scale, sy * scale
        ct = sub.cost(np.stack([xs[:, 0] + sx, xs[:, 1] + sy], axis=-1), w)
        tiny = dec2 < _TINY_STEP * _TINY_STEP
        accept = np.isfinite(ct) & ((ct < cost) | tiny)
        x[idx[accept], 0] += sx[accept]
        x[idx[accept], 1] += sy[accept]
        fresh[idx[accept]] = False
        lam[idx] = np.where(
            accept, np.maximum(lr * 0.1, _LAMBDA_MIN), np.minimum(lr * 10, _LAMBDA_MAX)
        )
        n_iter[idx] += 1
        # a rejected damped step shorter than tol (Fisher metric): nothing to gain
        step2 = a * sx * sx + 2.0 * b * sx * sy + c * sy * sy
        stuck = ~accept & (step2 < tol * tol)
        if stuck.any():
            status[idx[stuck]] = CONVERGED
            idx, sub = idx[~stuck], sub.take(~stuck)
            if idx.size == 0:
                break
    bad = ~np.isfinite(x).all(axis=-1)
    if np.any(bad):  # defensive: never hand out NaN
        x[bad] = start[bad]
        status[bad] = DEGENERATE
        fresh[bad] = False
    stale = np.flatnonzero(~fresh)
    if stale.size:
        info[:, stale] = prob.take(stale).information(x[stale])
    return x, status, n_iter, sym(info[0], info[1], info[2])


__all__ = ["MODELS", "ml"]
