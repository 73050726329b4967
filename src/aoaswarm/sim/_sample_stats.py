r"""Compiled per-bearing sample sums of the loop's measurement step, bit for bit numpy's.

The engine's measurement (:meth:`aoaswarm.sim.engine._Loop._measure`) reduces each UAV's
``N`` standard normals to their mean :math:`\bar z = \frac1N\sum_k z_k` and their sum of
squares :math:`\sum_k z_k^2` (for the scatter :math:`\sigma^2(\sum_k z_k^2 - N\bar z^2)`).
The numpy reference is ``zs.mean(-1)`` and ``(zs * zs).sum(-1)``; :func:`sample_sums` gives
the same numbers because it adds in numpy's order: ``np.add.reduce`` over a contiguous axis
starts from the identity 0 and adds numpy's pairwise sum (``pairwise_sum`` of numpy's
``loops_utils.h``): below 8 terms one by one; up to 128 terms eight interleaved partial sums
``r_0..r_7`` over the first ``8 floor(n/8)`` terms, combined as
:math:`((r_0+r_1)+(r_2+r_3))+((r_4+r_5)+(r_6+r_7))`, then the rest one by one. Longer rows
(``N > 128``, numpy splits them recursively) are left to numpy (:data:`MAX_SAMPLES`).

Everything the kernel calls is in this module: numba's disk cache does not notice a change
in another module that a cached function calls.
"""

from __future__ import annotations

import numba

#: longest row of samples the kernel sums (numpy's pairwise block, ``PW_BLOCKSIZE``)
MAX_SAMPLES = 128


@numba.njit(cache=True, inline="always")
def _term(v, square):
    return v * v if square else v


@numba.njit(cache=True, inline="always")
def _pairwise(a, i0, n, square):
    """numpy's ``pairwise_sum`` of ``a[i0:i0+n]`` (of its squares if ``square``), n <= 128."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += _term(a[i0 + i], square)
        return res
    r0, r1 = _term(a[i0], square), _term(a[i0 + 1], square)
    r2, r3 = _term(a[i0 + 2], square), _term(a[i0 + 3], square)
    r4, r5 = _term(a[i0 + 4], square), _term(a[i0 + 5], square)
    r6, r7 = _term(a[i0 + 6], square), _term(a[i0 + 7], square)
    i = i0 + 8
    stop = i0 + n - n % 8
    while i < stop:
        r0 += _term(a[i], square)
        r1 += _term(a[i + 1], square)
        r2 += _term(a[i + 2], square)
        r3 += _term(a[i + 3], square)
        r4 += _term(a[i + 4], square)
        r5 += _term(a[i + 5], square)
        r6 += _term(a[i + 6], square)
        r7 += _term(a[i + 7], square)
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < i0 + n:
        res += _term(a[i], square)
        i += 1
    return res


@numba.njit(cache=True)
def sample_sums(z, m, n, mean, sumsq):
    """``mean[b, i]`` and ``sumsq[b, i]`` of the samples ``z[b, i*n:(i+1)*n]``, ``i < m``.

    ``z (B, >= m*n)``; equal to numpy's ``zs.mean(-1)`` and ``(zs * zs).sum(-1)`` of
    ``zs = z[:, :m*n].reshape(B, m, n)`` (module docstring), ``n <= MAX_SAMPLES``.
    """
    for b in range(z.shape[0]):
        row = z[b]
        for i in range(m):
            mean[b, i] = (0.0 + _pairwise(row, i * n, n, False)) / n
            sumsq[b, i] = 0.0 + _pairwise(row, i * n, n, True)
