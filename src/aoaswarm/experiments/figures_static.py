"""Static-geometry figures: Figs. 2-3 (det J surfaces), the CRLB map, estimator efficiency,
and the numerical checks of the errata (DESIGN section 9).

Every number comes from :mod:`aoaswarm.core.geometry`, :mod:`aoaswarm.core.fisher` and
:mod:`aoaswarm.estimators`; this module only arranges, draws and compares.
"""

from __future__ import annotations

import numpy as np

from .figures_base import Record, claim
from .figures_common import figure, fmt, save_png, write_csv, write_json, write_netcdf
from .verdicts import AtMost, Measurement, SameSet

#: the paper's eight maximisers of Fig. 3, (phi_2, phi_3) [deg]
PAPER_FIG3_MAXIMA = {
    (60, 120),
    (60, 300),
    (120, 60),
    (120, 240),
    (240, 120),
    (240, 300),
    (300, 60),
    (300, 240),
}


def _surface_dataset(surf):
    import xarray as xr

    a, b = surf.labels
    return xr.Dataset(
        {"det_fim": ((b, a), np.asarray(surf.det))},
        coords={a: np.asarray(surf.phi_a), b: np.asarray(surf.phi_b)},
        attrs={
            "m": surf.m,
            "max_det": surf.max_det,
            "units": "rad; det for c0 = 2, d0 = 1",
            "maxima_rad": np.asarray(surf.maxima).ravel().tolist(),
        },
    )


def _draw_surface(m: int, title: str):
    from ..plots.geometry import det_figure

    fig = figure(size=(11.0, 4.5))[0]
    fig.clf()
    axes = (fig.add_subplot(1, 2, 1, projection="3d"), fig.add_subplot(1, 2, 2))
    det_figure(m, axes=axes, c0=2.0, d0=1.0, n=91)  # 4 deg steps: every maximum on the grid
    fig.suptitle(title)
    return fig


def fig2(run) -> list[Record]:
    """det J over (phi_1, phi_2) for M = 2, c0 = 2, d0 = 1 (paper Fig. 2)."""
    from ..core import geometry

    surf = geometry.det_surface(2, c0=2.0, d0=1.0, n=181)
    k = np.unravel_index(np.argmax(surf.det), surf.det.shape)
    grid_max = float(surf.det[k])
    dphi = abs(float(surf.phi_a[k[1]] - surf.phi_b[k[0]])) % np.pi
    num = geometry.numeric_max_det(
        c=[2.0, 2.0], d=[1.0, 1.0], n_starts=8, rng=np.random.default_rng(run.settings.seed)
    )
    num_sep = np.rad2deg(abs(float(num.angles[1] - num.angles[0])) % np.pi)
    img = save_png(
        run, _draw_surface(2, "Fig. 2: det J, M = 2, equal ranges (c0 = 2, d0 = 1)"), "fig2.png"
    )
    data = write_netcdf(run, "fig2.nc", _surface_dataset(surf))
    return [
        Record(
            key="fig2",
            title="Fig. 2: det J for M = 2 (c0 = 2, d0 = 1)",
            caption="The variation of the determinant of FIM with equal receive ranges for M = 2."
            " (a) det(J) as a function of phi_1 and phi_2. (b) contour plot.",
            image=img,
            data=data,
            claims=[
                claim(
                    "max det J",
                    "4",
                    f"{fmt(surf.max_det)} (closed form), {fmt(grid_max)} "
                    f"(181 x 181 grid), {fmt(num.det)} (multi-start BFGS)",
                    AtMost(1e-9, quantity="max |det - 4| of grid and BFGS"),
                    [surf.max_det, grid_max, num.det],
                    judged=max(abs(grid_max - 4.0), abs(num.det - 4.0)),
                ),
                claim(
                    "maximiser |phi_1 - phi_2|",
                    "pi/2 (90 deg)",
                    f"{fmt(np.rad2deg(dphi))} deg (grid), {fmt(num_sep)} deg (BFGS)",
                    AtMost(1e-3, quantity="max |separation - 90| of grid and BFGS", unit="deg"),
                    [float(np.rad2deg(dphi)), float(num_sep)],
                    judged=max(abs(np.rad2deg(dphi) - 90), abs(num_sep - 90)),
                ),
            ],
            params={"c0": 2.0, "d0": 1.0, "grid": 181},
        )
    ]


def fig3(run) -> list[Record]:
    """det J over (phi_2, phi_3), phi_1 = 0, for M = 3 (paper Fig. 3)."""
    from ..core import geometry

    surf = geometry.det_surface(3, c0=2.0, d0=1.0, n=181)
    grid_max = float(np.max(surf.det))
    mx = np.rad2deg(np.asarray(surf.maxima))
    ours = {(round(a) % 360, round(b) % 360) for a, b in mx}
    inner = {p for p in ours if 0 < p[0] < 360 and 0 < p[1] < 360}
    num = geometry.numeric_max_det(
        c=[2.0] * 3, d=[1.0] * 3, n_starts=8, rng=np.random.default_rng(run.settings.seed)
    )
    img = save_png(
        run,
        _draw_surface(3, "Fig. 3: det J, M = 3, equal ranges (c0 = 2, d0 = 1, phi_1 = 0)"),
        "fig3.png",
    )
    data = write_netcdf(run, "fig3.nc", _surface_dataset(surf))
    listed = ", ".join(f"{{{a}, {b}}}" for a, b in sorted(inner))
    return [
        Record(
            key="fig3",
            title="Fig. 3: det J for M = 3 (c0 = 2, d0 = 1, phi_1 = 0)",
            caption="The variation of the determinant of FIM with equal receive ranges for M = 3."
            " (a) det(J) as a function of phi_2 and phi_3. (b) contour plot with maxima '+'.",
            image=img,
            data=data,
            claims=[
                claim(
                    "max det J",
                    "9",
                    f"{fmt(surf.max_det)} (closed form), {fmt(grid_max)} "
                    f"(grid), {fmt(num.det)} (BFGS)",
                    AtMost(1e-9, quantity="max |det - 9| of grid and BFGS"),
                    [surf.max_det, grid_max, num.det],
                    judged=max(abs(grid_max - 9.0), abs(num.det - 9.0)),
                ),
                claim(
                    "maximisers {phi_2, phi_3} in (0, 360) deg",
                    "{60,120}, {60,300}, {120,60}, {120,240}, {240,120}, {240,300}, "
                    "{300,60}, {300,240}",
                    f"{len(inner)} pairs: {listed}",
                    SameSet(quantity="the set of grid maximisers"),
                    sorted(inner),
                    judged=(sorted(inner), sorted(PAPER_FIG3_MAXIMA)),
                ),
            ],
            params={"c0": 2.0, "d0": 1.0, "grid": 181},
        )
    ]


def crlb_map(run) -> list[Record]:
    """Extra: sqrt(tr CRLB) over emitter positions for the paper's 3-UAV start, one step."""
    from ..core import fisher, geometry
    from ..plots.maps import crlb_map_data, draw_crlb_map

    sc = run.scenario("paper-3uav")
    noise, n = sc.noise_model(), sc.noise.samples
    sensors = sc.swarm.positions
    emitter = np.array(sc.emitter.position)
    k = run.settings.map_points
    extent = (-25000.0, 15000.0, -20000.0, 20000.0)
    cmap = crlb_map_data(
        sensors, noise, extent=extent, resolution=k, samples=n, variance_term=sc.noise.variance_term
    )
    at_true = float(np.sqrt(fisher.trace_crlb(sensors, emitter, noise, samples=n)))
    # the same ranges at the optimal angles (DESIGN section 5)
    r = np.hypot(*(sensors - emitter).T)
    opt = geometry.optimal_angles(r, noise)
    best = emitter + r[:, None] * np.stack([np.cos(opt.angles), np.sin(opt.angles)], -1)
    at_opt = float(np.sqrt(fisher.trace_crlb(best, emitter, noise, samples=n)))
    import xarray as xr

    ds = xr.Dataset(
        {"rms_crlb_m": (("y", "x"), cmap.bound)},
        coords={"x": cmap.x, "y": cmap.y},
        attrs={"sensors": sensors.ravel().tolist(), "samples": n},
    )
    data = write_netcdf(run, "extra_crlb_map.nc", ds)
    fig, ax = figure(size=(6.4, 5.2))
    draw_crlb_map(cmap, emitter=emitter, ax=ax)
    ax.set_title(f"CRLB map of the paper's start, M = 3, N = {n}")
    img = save_png(run, fig, "extra_crlb_map.png")
    return [
        Record(
            key="crlb_map",
            title="Extra: CRLB map of the paper's 3-UAV start geometry",
            caption="sqrt(tr CRLB) of one step (N samples per UAV) as a function of the emitter "
            "position, for the UAVs at the paper's start positions.",
            image=img,
            data=data,
            group="extra",
            claims=[
                claim(
                    "start geometry: sqrt(tr CRLB) at the emitter, one step",
                    "'poor initial deployment' (sec. VI-C)",
                    f"{fmt(at_true)} m",
                    Measurement("the paper gives no number for its start geometry"),
                    at_true,
                ),
                claim(
                    "same ranges at the optimal angles (DESIGN 5)",
                    "-",
                    f"{fmt(at_opt)} m ({fmt(at_true / at_opt)} x better)",
                    Measurement(),
                    [at_opt, at_true / at_opt],
                ),
            ],
            params={"grid": k, "samples": n},
        )
    ]


def efficiency(run) -> list[Record]:
    """Extra: RMSE / sqrt(tr CRLB) of PLE, BC-PLE and ML (bearing and full models)."""
    from .. import estimators as est
    from ..core import fisher, geometry

    sc = run.scenario("paper-3uav")
    noise, n = sc.noise_model(), sc.noise.samples
    R = run.settings.efficiency_runs
    ranges_km = np.array([1.5, 3.0, 6.0, 12.0, 20.0])
    rng = np.random.default_rng(np.random.SeedSequence(run.settings.seed, spawn_key=(7,)))
    names = ("PLE", "BC-PLE", "ML bearing", "ML full")
    ratio = {k: [] for k in names}
    bound_with, bound_without, rmse_rows = [], [], {k: [] for k in names}
    emitter = np.zeros(2)
    for rk in ranges_km:
        r = np.full(3, 1000.0 * rk)
        ang = geometry.optimal_angles(r, noise).angles + np.pi / 7
        s = r[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
        meas = est.measure(np.broadcast_to(s, (R, 3, 2)), emitter, noise, samples=n, rng=rng)
        S = np.broadcast_to(s, (R, 3, 2))
        fits = {
            "PLE": est.ple(S, meas.mean),
            "BC-PLE": est.bc_ple(S, meas.mean, noise=noise, samples=n),
            "ML bearing": est.ml(S, meas.mean, noise=noise, samples=n),
            "ML full": est.ml(
                S, meas.mean, noise=noise, samples=n, model="full", scatter=meas.scatter
            ),
        }
        b0 = float(np.sqrt(fisher.trace_crlb(s, emitter, noise, samples=n, variance_term=False)))
        b1 = float(np.sqrt(fisher.trace_crlb(s, emitter, noise, samples=n, variance_term=True)))
        bound_without.append(b0)
        bound_with.append(b1)
        for k, f in fits.items():
            e = np.asarray(f.x) - emitter
            rmse = float(np.sqrt(np.mean(np.sum(e * e, axis=-1))))
            rmse_rows[k].append(rmse)
            ratio[k].append(rmse / (b1 if k == "ML full" else b0))
    cols = {
        "range_km": ranges_km,
        "crlb_no_variance_term_m": bound_without,
        "crlb_variance_term_m": bound_with,
    }
    for k in names:
        cols[f"rmse_{k.replace(' ', '_').replace('-', '_')}_m"] = rmse_rows[k]
    data = write_csv(
        run,
        "extra_efficiency.csv",
        cols,
        header=[f"{R} Monte Carlo runs per range, N = {n} samples, M = 3"],
    )
    fig, ax = figure(size=(6.4, 4.2))
    for k in names:
        ax.plot(ranges_km, ratio[k], "o-", label=k)
    # one sigma of an RMSE ratio from R runs of a 2-D error: about 1 / sqrt(2 * 2R)
    band = 1.0 / np.sqrt(4.0 * R)
    ax.axhspan(1 - 2 * band, 1 + 2 * band, color="0.85", label="1 +- 2 s.e.")
    ax.axhline(1.0, color="k", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("range to the emitter [km]")
    ax.set_ylabel("RMSE / sqrt(tr CRLB)")
    ax.set_title(f"Estimator efficiency ({R} runs, M = 3, N = {n})")
    ax.legend(fontsize="small")
    img = save_png(run, fig, "extra_efficiency.png")
    ml_b, ml_f = np.array(ratio["ML bearing"]), np.array(ratio["ML full"])
    tol = 3 * band
    return [
        Record(
            key="efficiency",
            title="Extra: estimator efficiency (RMSE against the CRLB)",
            caption="Three UAVs at equal range in the optimal (tight-frame) geometry, one step "
            "of N bearing samples each. ML on mean bearings is compared with the CRLB without "
            "the variance term, ML on the full statistics with the CRLB with it (DESIGN 4).",
            image=img,
            data=data,
            group="extra",
            claims=[
                claim(
                    "ML (mean bearings) RMSE / CRLB without variance term",
                    "ML reaches the bound [4]",
                    ", ".join(fmt(v) for v in ml_b),
                    AtMost(
                        tol,
                        partly=2 * tol,
                        quantity="max over ranges of |RMSE / CRLB - 1| (3 s.e.)",
                    ),
                    ml_b,
                    judged=float(np.max(np.abs(ml_b - 1))),
                ),
                claim(
                    "ML (full statistics) RMSE / CRLB with variance term",
                    "- (DESIGN 4: the scatter-aware ML reaches the bound with the variance term)",
                    ", ".join(fmt(v) for v in ml_f),
                    AtMost(
                        tol,
                        partly=2 * tol,
                        quantity="max over ranges of |RMSE / CRLB - 1| (3 s.e.)",
                    ),
                    ml_f,
                    judged=float(np.max(np.abs(ml_f - 1))),
                ),
            ],
            params={
                "runs": R,
                "ranges_km": ranges_km.tolist(),
                "samples": n,
                "tolerance": f"3 s.e. = {fmt(tol)}",
            },
            notes=[
                f"Ranges {', '.join(fmt(v) for v in ranges_km)} km; the ratios are listed "
                "in that order."
            ],
        )
    ]


def errata_checks(seed: int = 0) -> dict:
    """Numerical checks of the paper's errata (DESIGN section 9), keyed by erratum number."""
    from ..core import fisher, geometry
    from ..core.angles import wrap_2pi
    from ..core.noise import RangeDependentNoise

    rng = np.random.default_rng(seed)
    noise = RangeDependentNoise()
    s = rng.uniform(-8000, 8000, size=(4, 2))
    e = np.array([300.0, -200.0])
    J = fisher.fim(s, e, noise)
    _, _, c, d, cos2, sin2 = fisher.coefficients(s, e, noise)
    phi = np.arctan2(e[1] - s[:, 1], e[0] - s[:, 0])
    i, j = np.triu_indices(4, k=1)
    eq13 = 4 * np.sum(d[i] * d[j] * np.sin(phi[j] - phi[i]) ** 2) + c.sum() ** 2 - d.sum() ** 2
    tr_eq15 = 4 * c.sum() / (c.sum() ** 2 - (d * cos2).sum() ** 2 - (d * sin2).sum() ** 2)
    dd = np.array([1.0, 1.0, 1.5])
    g = geometry.optimal_angles_cd(dd + 0.0, dd)
    paper_test = bool(np.all(dd**2 <= np.sum(dd**2) - dd**2))  # the paper's eq. 25
    tri = geometry.optimal_angles_cd([3.0, 3.0, 3.0], [1.0, 1.2, 1.5])
    r = 3000.0
    beta = noise.a / (noise.snr0 * noise.r0**2)
    c0 = float(geometry.receiver_coefficients([r], noise)[0][0])
    table_phi = (1.53, 0.96)
    return {
        "1": {
            "eq13_over_detJ": float(eq13 / np.linalg.det(J)),
            "eq15_over_trace": float(tr_eq15 / np.trace(np.linalg.inv(J))),
        },
        "2": {
            "d": dd.tolist(),
            "tight": bool(g.tight),
            "residual": g.residual,
            "paper_test_accepts": paper_test,
        },
        "3": {"phi_deg": np.rad2deg(tri.angles).tolist()},
        "4": {
            "c0": c0,
            "2/r^2 + 1/(beta r^4)": 2 / r**2 + 1 / (beta * r**4),
            "2/r + 1/(beta r^4)": 2 / r + 1 / (beta * r**4),
        },
        "8": {
            "table_phi_pi": table_phi[0],
            "table_phi_2pi": table_phi[1],
            "wrap_2pi_of_phi_pi": float(wrap_2pi(table_phi[0])),
        },
    }


def write_errata(run) -> str:
    return write_json(run, "errata_checks.json", errata_checks(run.settings.seed))
