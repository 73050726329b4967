r"""Optimal static receiver geometry (paper sec. III, DESIGN section 5).

With the ranges fixed and the bearings :math:`\phi_i` free, maximising :math:`\det J` (and,
equivalently, minimising :math:`\operatorname{tr} J^{-1}`, since :math:`C` is fixed) means
minimising :math:`|Z|` with

.. math::
    Z = \sum_i d_i e^{2j\phi_i}, \qquad \det J = \tfrac14 \left(C^2 - |Z|^2\right).

Each receiver is a vector of length :math:`|d_i|` at angle :math:`2\phi_i` (:math:`+\pi` when
:math:`d_i < 0`). If the polygon inequality :math:`\max_m |d_m| \le \sum_{i \ne m} |d_i|`
holds (erratum 2: the paper's eq. 25 tests squares instead), the vectors close into a polygon,
:math:`Z = 0` (a tight frame) and :math:`\det J = C^2/4`. Otherwise the dominant receiver
:math:`m` points against all the others and
:math:`\det J = \tfrac14 (C^2 - (|d_m| - \sum_{i\ne m}|d_i|)^2)`.

Angles are defined modulo :math:`\pi` (a receiver and its mirror through the emitter carry the
same information); results are wrapped to :math:`(-\pi/2, \pi/2]` with :math:`\phi_1 = 0`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ._validate import as_float_array, positive_int, positive_scalar
from .angles import wrap_pi
from .noise import NoiseModel

CASES = ("single", "pair", "triangle", "tight_frame", "dominant")


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class OptimalGeometry:
    r"""Optimal bearings for fixed ranges (result of :func:`optimal_angles`).

    Attributes
    ----------
    angles : ndarray, shape (M,)
        Bearings [rad] in the order of the ranges, :math:`\phi_1 = 0`, in
        :math:`(-\pi/2, \pi/2]` (each is defined modulo :math:`\pi`).
    det : float
        :math:`\max \det J` at these ranges for one sample per receiver.
    tight : bool
        Whether the polygon inequality holds, i.e. a tight frame (:math:`Z = 0`) exists.
    case : str
        ``"single"`` (M = 1), ``"pair"`` (M = 2), ``"triangle"`` (M = 3, paper eq. 19),
        ``"tight_frame"`` (M >= 4) or ``"dominant"`` (M >= 3, inequality violated).
    residual : float
        :math:`\min |Z|`: 0 if tight, else :math:`|d_m| - \sum_{i \ne m} |d_i|`.
    c, d : ndarray, shape (M,)
        The per-receiver coefficients :math:`c_i`, :math:`d_i` used.
    """

    angles: np.ndarray
    det: float
    tight: bool
    case: str
    residual: float
    c: np.ndarray
    d: np.ndarray

    @property
    def angles_deg(self) -> np.ndarray:
        """:attr:`angles` in degrees."""
        return np.degrees(self.angles)


@dataclass(frozen=True)
class NumericMax:
    r"""Result of :func:`numeric_max_det`; array fields have the batch shape of the input.

    Attributes
    ----------
    angles : ndarray, shape (..., M)
        Best bearings found [rad], :math:`\phi_1 = 0`, in :math:`(-\pi/2, \pi/2]`.
    det : ndarray, shape (...)
        :math:`\det J` at those bearings.
    residual : ndarray, shape (...)
        :math:`|Z|` there.
    success : ndarray of bool, shape (...)
        The best start met the gradient tolerance.
    n_starts, n_iter : int
        Random starts per set; Newton iterations run.
    """

    angles: np.ndarray
    det: np.ndarray
    residual: np.ndarray
    success: np.ndarray
    n_starts: int
    n_iter: int


def _ranges(ranges, *, batch=False) -> np.ndarray:
    r = as_float_array("ranges", ranges, last_dims=(-1,))
    if (r.ndim != 1 and not batch) or r.shape[-1] < 1:
        want = "(..., M)" if batch else "(M,)"
        raise InputError(f"`ranges` must have shape {want} with M >= 1, got {r.shape}")
    if np.any(r <= 0):
        raise InputError(f"`ranges` must be positive, got {r.tolist()}")
    return r


def receiver_coefficients(ranges, noise, *, variance_term=True):
    r"""Per-sample :math:`c_i = g_i + h_i`, :math:`d_i = h_i - g_i` at the given ranges.

    Parameters
    ----------
    ranges : array_like, shape (..., M)
        Receiver-to-emitter ranges [m], positive.
    noise : NoiseModel
    variance_term : bool

    Returns
    -------
    c, d : ndarray, shape (..., M)
    """
    r = _ranges(ranges, batch=True)
    if not isinstance(noise, NoiseModel):
        raise InputError(f"`noise` must be a NoiseModel, got {type(noise).__name__}")
    g, h = noise.information_terms(r * r, variance_term=variance_term)
    g = np.asarray(g, dtype=np.float64)
    h = np.zeros_like(g) if h is None else np.asarray(h, dtype=np.float64)
    return g + h, h - g


def _cd(c, d, *, batch=False):
    c = as_float_array("c", c, last_dims=(-1,))
    d = as_float_array("d", d, last_dims=(-1,))
    if (c.ndim != 1 and not batch) or c.shape != d.shape or c.shape[-1] < 1:
        want = "of one shape (..., M)" if batch else "1-D of one length"
        raise InputError(f"`c` and `d` must be {want}, got {c.shape} and {d.shape}")
    if np.any(c < np.abs(d)):
        raise InputError("`c` must satisfy c_i >= |d_i| (c = g + h, d = h - g, g, h >= 0)")
    return c, d


def det_from_angles(c, d, angles) -> np.ndarray:
    r""":math:`\det J = \tfrac14 (C^2 - X^2 - Y^2)` from coefficients and bearings.

    Parameters
    ----------
    c, d : array_like, shape (..., M)
        Per-receiver coefficients (e.g. from :func:`receiver_coefficients`; the paper's
        Figs. 2-3 use :math:`c_0 = 2`, :math:`d_0 = 1`).
    angles : array_like, shape (..., M)
        Bearings :math:`\phi_i` [rad]; all three broadcast.

    Returns
    -------
    ndarray, shape (...)
    """
    c = as_float_array("c", c, last_dims=(-1,))
    d = as_float_array("d", d, last_dims=(-1,))
    a = as_float_array("angles", angles, last_dims=(-1,))
    C = c.sum(axis=-1)
    X = (d * np.cos(2 * a)).sum(axis=-1)
    Y = (d * np.sin(2 * a)).sum(axis=-1)
    return 0.25 * (C * C - X * X - Y * Y)


def _triangle(a: float, b: float, c: float) -> tuple[float, float]:
    r"""Directions of sides ``b`` and ``c`` closing a triangle with side ``a`` at angle 0.

    Solves :math:`a + b e^{j\theta_b} + c e^{j\theta_c} = 0` with :math:`\theta_b \ge 0`,
    :math:`\theta_c \le 0` (paper eq. 19 with the signs of erratum 3):
    :math:`\cos\theta_b = (c^2 - a^2 - b^2)/(2ab)`, :math:`\cos\theta_c = (b^2 - a^2 -
    c^2)/(2ac)`. Requires the triangle inequality; zero sides are allowed.
    """
    if a == 0.0:  # then b == c: any direction for b, c opposite to it
        return 0.0, -np.pi
    if b == 0.0:
        return 0.0, -np.pi
    if c == 0.0:
        return np.pi, 0.0
    cb = np.clip((c * c - a * a - b * b) / (2 * a * b), -1.0, 1.0)
    cc = np.clip((b * b - a * a - c * c) / (2 * a * c), -1.0, 1.0)
    return float(np.arccos(cb)), -float(np.arccos(cc))


def _three_groups(lengths: np.ndarray) -> np.ndarray:
    """Partition into three groups whose sums all satisfy the triangle inequality.

    Longest-first greedy (each length to the currently lightest group). If the polygon
    inequality holds (max <= S/2) every group sum is <= S/2: a group with one member holds at
    most the maximum; otherwise its last member x is at most the fourth largest, x <= S/4,
    and the group was the lightest before, <= (S - x)/3, so its sum is <= S/3 + 2x/3 <= S/2.
    """
    group = np.empty(lengths.size, dtype=np.intp)
    load = np.zeros(3)
    for i in np.argsort(-lengths, kind="stable"):
        k = int(np.argmin(load))
        group[i] = k
        load[k] += lengths[i]
    return group


def optimal_angles_cd(c, d) -> OptimalGeometry:
    r"""Closed-form optimal bearings for per-receiver coefficients :math:`c_i, d_i`.

    See :func:`optimal_angles`; this entry point takes the coefficients directly (useful for
    the paper's normalised examples). Vector :math:`i` has length :math:`|d_i|` and
    direction :math:`\theta_i = 2\phi_i + \pi[d_i < 0]`:

    - tight (polygon inequality): M = 2, antiparallel; M = 3, the triangle of eq. 19;
      M >= 4, the vectors split into three groups (:func:`_three_groups`), aligned within a
      group, the three group sums closing a triangle;
    - otherwise the dominant vector against all others aligned.
    """
    c, d = _cd(c, d)
    m_count = c.size
    lengths = np.abs(d)
    offset = np.where(d < 0, np.pi, 0.0)
    total = lengths.sum()
    m = int(np.argmax(lengths))
    rest = total - lengths[m]
    tight = bool(lengths[m] <= rest * (1.0 + 1e-12))
    theta = np.zeros(m_count)
    if m_count == 1:
        case = "single"
        tight = bool(lengths[0] == 0.0)
    elif not tight:
        case = "pair" if m_count == 2 else "dominant"
        theta[:] = np.pi
        theta[m] = 0.0
    elif m_count == 2:
        case = "pair"
        theta[1] = np.pi
    elif m_count == 3:
        case = "triangle"
        theta[1], theta[2] = _triangle(*lengths)
    else:
        case = "tight_frame"
        group = _three_groups(lengths)
        sums = np.array([lengths[group == k].sum() for k in range(3)])
        tb, tc = _triangle(*sums)
        theta = np.array([0.0, tb, tc])[group]
    phi = 0.5 * (theta - offset)
    phi = 0.5 * np.asarray(wrap_pi(2.0 * (phi - phi[0])))
    phi[0] = 0.0
    residual = 0.0 if tight else float(lengths[m] - rest)
    C = float(c.sum())
    det = 0.25 * (C * C - residual * residual)
    return OptimalGeometry(
        angles=_frozen(phi),
        det=float(det),
        tight=tight,
        case=case,
        residual=residual,
        c=_frozen(c),
        d=_frozen(d),
    )


def optimal_angles(ranges, noise, *, variance_term=True) -> OptimalGeometry:
    r"""Bearings maximising :math:`\det J` for fixed ranges (DESIGN section 5).

    Parameters
    ----------
    ranges : array_like, shape (M,)
        Receiver-to-emitter ranges [m].
    noise : NoiseModel
    variance_term : bool
        Include the information of the range-dependent variance.

    Returns
    -------
    OptimalGeometry
        ``angles`` (:math:`\phi_1 = 0`, one per range in the given order), ``det`` (for one
        sample per receiver; N samples multiply it by :math:`N^2`), ``tight``, ``case``.

    Notes
    -----
    For M = 2 with :math:`d_1 d_2 > 0` the receivers subtend :math:`\pi/2`; if the signs of
    :math:`d_1, d_2` differ (one receiver beyond the range where :math:`h_i = g_i`, about
    22.4 km with the default noise) they are best aligned.
    """
    c, d = receiver_coefficients(_ranges(ranges), noise, variance_term=variance_term)
    return optimal_angles_cd(c, d)


def uniform_angular_array(m, *, spacing="2pi/M") -> np.ndarray:
    r"""Equal-range optimal arrays (paper eqs. 32-33): :math:`\phi_k = k\,\Delta`.

    Parameters
    ----------
    m : int
        Number of receivers; ``"2pi/M"`` needs M >= 3 (M = 2 would be collinear), ``"pi/M"``
        needs M >= 2.
    spacing : {"2pi/M", "pi/M"}
        The uniform angular array (UAA) or the paper's "non-UAA" of spacing :math:`\pi/M`.

    Returns
    -------
    ndarray, shape (M,)
        Bearings [rad], starting at 0.
    """
    m = positive_int("m", m)
    if spacing == "2pi/M":
        if m < 3:
            raise InputError(f"`m` must be >= 3 for spacing 2pi/M, got {m}")
        step = 2 * np.pi / m
    elif spacing == "pi/M":
        if m < 2:
            raise InputError(f"`m` must be >= 2 for spacing pi/M, got {m}")
        step = np.pi / m
    else:
        raise InputError(f"`spacing` must be '2pi/M' or 'pi/M', got {spacing!r}")
    return step * np.arange(m)


@dataclass(frozen=True)
class DetSurface:
    r""":math:`\det J` over a grid of two bearings (the paper's Figs. 2 and 3).

    ``det[k, l]`` is the value at ``(phi_a[l], phi_b[k])`` (``meshgrid`` "xy" order), and
    ``maxima`` holds the exact maximisers inside the grid, shape (K, 2), as (a, b) pairs.
    """

    m: int
    phi_a: np.ndarray
    phi_b: np.ndarray
    det: np.ndarray
    maxima: np.ndarray
    max_det: float
    labels: tuple[str, str]


def det_surface(m, *, c0=2.0, d0=1.0, n=181) -> DetSurface:
    r"""The paper's equal-range example: :math:`\det J` as a function of two bearings.

    M = 2: over :math:`(\phi_1, \phi_2) \in [0, 2\pi]^2` (Fig. 2, maximum
    :math:`(2c_0)^2/4`, 4 for :math:`c_0 = 2`, on :math:`|\phi_1 - \phi_2| = \pi/2
    \pmod \pi`; ``maxima`` lists the multiples of :math:`\pi/2` on those lines). M = 3:
    :math:`\phi_1 = 0`, over :math:`(\phi_2, \phi_3)` (Fig. 3, maximum 9 at the eight pairs
    of 60/120/240/300 deg with :math:`Z = 0`).

    Parameters
    ----------
    m : {2, 3}
    c0, d0 : float
        Common coefficients (:math:`c_0 \ge |d_0|`).
    n : int
        Grid points per axis (181 gives 2 deg steps and hits every maximum).
    """
    m = positive_int("m", m)
    if m not in (2, 3):
        raise InputError(f"`m` must be 2 or 3 for a surface of two bearings, got {m}")
    c0 = positive_scalar("c0", c0)
    d0 = float(d0)
    if not np.isfinite(d0) or abs(d0) > c0:
        raise InputError(f"`d0` must be finite with |d0| <= c0, got {d0!r}")
    n = positive_int("n", n)
    if n < 2:
        raise InputError(f"`n` must be >= 2, got {n}")
    grid = np.linspace(0.0, 2 * np.pi, n)
    A, B = np.meshgrid(grid, grid)
    if m == 2:
        angles = np.stack([A, B], axis=-1)
        labels = ("phi_1", "phi_2")
        cand = np.arange(5) * (np.pi / 2)
    else:
        angles = np.stack([np.zeros_like(A), A, B], axis=-1)
        labels = ("phi_2", "phi_3")
        cand = np.arange(13) * (np.pi / 6)
    c = np.full(m, c0)
    d = np.full(m, d0)
    det = det_from_angles(c, d, angles)
    max_det = 0.25 * (m * c0) ** 2
    # exact maximisers on a lattice of candidates: those with Z = 0
    pa, pb = (x.ravel() for x in np.meshgrid(cand, cand))
    full = np.stack([pa, pb], -1) if m == 2 else np.stack([np.zeros_like(pa), pa, pb], -1)
    on_max = np.abs(det_from_angles(c, d, full) - max_det) <= 1e-12 * max_det
    maxima = np.stack([pa[on_max], pb[on_max]], -1)
    return DetSurface(
        m=m,
        phi_a=_frozen(grid),
        phi_b=_frozen(grid),
        det=_frozen(det),
        maxima=_frozen(maxima),
        max_det=float(max_det),
        labels=labels,
    )


def _newton_min_z2(w, theta, max_iter):
    r"""Damped Newton (Levenberg-Marquardt) on :math:`f = |\sum_k w_k e^{j\theta_k}|^2`.

    ``w`` (B, M) real weights, ``theta`` (B, M) starts; :math:`\theta_1` stays fixed. With
    :math:`a_k = w_k e^{j\theta_k}`: :math:`\partial_k f = -2\,\mathrm{Im}(\bar Z a_k)`,
    :math:`\partial_{kl} f = 2\,\mathrm{Re}(\bar a_l a_k) - 2\delta_{kl}\mathrm{Re}(\bar Z
    a_k)`. A step solves :math:`(H + \lambda I) s = -\nabla f` and is kept only if it
    lowers :math:`f`; :math:`\lambda` shrinks after a success and grows after a failure.
    Rows stop once their gradient is below ``1e-14`` (the weights sum to 1 in magnitude).
    """

    def evaluate(wa, th):
        a = wa * np.exp(1j * th)
        z = a.sum(axis=-1)
        return a, z, (z * z.conj()).real

    theta = np.array(theta, dtype=np.float64)
    n = w.shape[-1] - 1
    eye = np.eye(n)
    lam = np.ones(w.shape[0])
    _, _, f = evaluate(w, theta)
    converged = np.zeros(w.shape[0], dtype=bool)
    active = np.arange(w.shape[0])
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - reported as n_iter
        wa, th, la = w[active], theta[active], lam[active]
        a, z, fa = evaluate(wa, th)
        af = a[:, 1:]
        grad = -2.0 * (z.conj()[:, None] * af).imag
        done = np.abs(grad).max(axis=-1) <= 1e-14
        converged[active[done]] = True
        keep = ~done
        if not keep.any():
            active = active[keep]
            break
        active, wa, th, la, af, z, fa, grad = (
            x[keep] for x in (active, wa, th, la, af, z, fa, grad)
        )
        hess = 2.0 * (af.conj()[:, None, :] * af[:, :, None]).real
        hess[:, np.arange(n), np.arange(n)] -= 2.0 * (z.conj()[:, None] * af).real
        try:
            step = np.linalg.solve(hess + la[:, None, None] * eye, -grad[..., None])[..., 0]
        except np.linalg.LinAlgError:
            lam[active] = la * 4.0
            continue
        trial = th.copy()
        trial[:, 1:] += step
        _, _, f_t = evaluate(wa, trial)
        ok = f_t <= fa
        theta[active] = np.where(ok[:, None], trial, th)
        f[active] = np.where(ok, f_t, fa)
        lam[active] = np.clip(np.where(ok, la * 0.25, la * 4.0), 1e-12, 1e12)
    return theta, f, converged, it


def numeric_max_det(
    ranges=None, noise=None, *, c=None, d=None, variance_term=True, n_starts=16, rng, max_iter=300
) -> NumericMax:
    r"""Multi-start numerical maximisation of :math:`\det J` over the bearings.

    Used to verify the closed forms; it knows nothing about polygons. Each start draws
    :math:`2\phi_2, \ldots, 2\phi_M` uniformly (:math:`\phi_1 = 0`) and runs damped Newton
    on :math:`|Z|^2/(\sum_i |d_i|)^2` with the analytic gradient and Hessian; the best start
    of each set wins. Vectorized over starts and over a batch of sets.

    Parameters
    ----------
    ranges, noise : optional
        Ranges [m], shape (..., M), and noise model, or instead
    c, d : array_like, shape (..., M), optional
        the coefficients directly.
    variance_term : bool
        Used with ``ranges``.
    n_starts : int
    rng : numpy.random.Generator
        Source of the random starts.
    max_iter : int
        Newton iterations (all starts advance together).
    """
    if (ranges is None) == (c is None and d is None):
        raise InputError("give either `ranges` (with `noise`) or `c` and `d`")
    if ranges is not None:
        c, d = receiver_coefficients(ranges, noise, variance_term=variance_term)
    elif c is None or d is None:
        raise InputError("`c` and `d` must be given together")
    c, d = _cd(c, d, batch=True)
    n_starts = positive_int("n_starts", n_starts)
    max_iter = positive_int("max_iter", max_iter)
    if not isinstance(rng, np.random.Generator):
        raise InputError(f"`rng` must be a numpy.random.Generator, got {type(rng).__name__}")
    batch, m = c.shape[:-1], c.shape[-1]
    cf, df = c.reshape(-1, m), d.reshape(-1, m)
    scale = np.abs(df).sum(axis=-1)
    w = df / np.where(scale > 0, scale, 1.0)[:, None]
    n_sets = cf.shape[0]
    theta0 = rng.uniform(0.0, 2 * np.pi, (n_sets, n_starts, m))
    theta0[..., 0] = 0.0
    if m == 1:
        theta, f, conv, n_iter = theta0.reshape(-1, 1), w.repeat(n_starts, 0)[:, 0] ** 2, None, 0
        conv = np.ones(theta.shape[0], dtype=bool)
    else:
        theta, f, conv, n_iter = _newton_min_z2(
            np.repeat(w, n_starts, axis=0), theta0.reshape(-1, m), max_iter
        )
    f = f.reshape(n_sets, n_starts)
    best = np.argmin(f, axis=1)
    rows = np.arange(n_sets)
    theta = theta.reshape(n_sets, n_starts, m)[rows, best]
    angles = 0.5 * np.asarray(wrap_pi(theta))
    det = det_from_angles(cf, df, angles)
    residual = np.sqrt(np.maximum(f[rows, best], 0.0)) * scale
    success = conv.reshape(n_sets, n_starts)[rows, best]
    return NumericMax(
        angles=_frozen(angles.reshape(*batch, m)),
        det=_frozen(det.reshape(batch)),
        residual=_frozen(residual.reshape(batch)),
        success=np.asarray(success.reshape(batch)),
        n_starts=n_starts,
        n_iter=int(n_iter),
    )


__all__ = [
    "CASES",
    "DetSurface",
    "NumericMax",
    "OptimalGeometry",
    "det_from_angles",
    "det_surface",
    "numeric_max_det",
    "optimal_angles",
    "optimal_angles_cd",
    "receiver_coefficients",
    "uniform_angular_array",
]
