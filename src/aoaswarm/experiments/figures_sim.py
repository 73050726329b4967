"""Closed-loop figures: Fig. 12 (2 UAVs), Fig. 13 (a-c) (3 UAVs), Fig. 14 (wind) and the
accumulated-vs-instantaneous CRTO objective.

Every run is :func:`aoaswarm.sim.simulate_runs` (through :meth:`Run.simulate`) on the
``paper-*`` presets with this run's Monte Carlo size; the plots are
:mod:`aoaswarm.plots.sim`. The paths shown are of the run with the median final error.
"""

from __future__ import annotations

import math

import numpy as np

from .figures_base import Record, claim
from .figures_common import (
    bound_of,
    figure,
    first_step,
    fmt,
    geo_mean,
    median_error,
    median_run,
    paths_csv,
    rmse_curves,
    save_png,
    write_csv,
)
from .figures_learning import dcag_model
from .verdicts import AtLeast, Between, Measurement

_CAP12 = (
    "The performance of DCAG method with two UAVs. (a) Generated paths based on DCAG "
    "method for two UAVs. (b) Evolution of angles. (c) Straight-line paths. (d) Evolution "
    "of RMSE of paths based on CRLB and straight-line paths."
)
_CAP13 = (
    "The performance of DCAG method. (a) The first classical generated paths for three "
    "UAVs based on DCAG method. (b) The second classical generated paths for three UAVs "
    "based on the CRLB. (c) Performance comparison of generated paths based on DCAG "
    "method, CRTO method and straight-line paths. (d) Performance comparison of average "
    "computing time based on DCAG and CRTO method."
)
_CAP14 = (
    "The performance of DCAG method in turbulence. (a) Generated paths based on DCAG for "
    "three UAVs with disturbance. (b) Evolution of RMSE of paths with disturbance and "
    "without disturbance based on DCAG."
)

#: the central decision delay of the paper's remark in sec. IV ("more than 2 seconds")
CRTO_DELAY_S = 2.0


def _ranges(result, b: int, t: int = -1) -> np.ndarray:
    d = result.positions[b, t] - result.emitter[b, t]
    return np.hypot(d[:, 0], d[:, 1])


def _paths_panel(run, result, b: int, key: str, title: str, header: str):
    from ..plots.sim import plot_paths

    fig, ax = figure(size=(6.0, 6.0))
    plot_paths(result, run=b, ax=ax)
    ax.set_title(title)
    return save_png(run, fig, f"{key}.png"), paths_csv(
        run, f"{key}.csv", result, [b], header=[header]
    )


def _rmse_panel(run, results: dict, key: str, title: str):
    from ..plots.sim import plot_rmse

    fig, ax = figure(size=(7.0, 4.8))
    for label, res in results.items():
        plot_rmse(res, ax=ax, label=label, bound=False)
        bound, legend = bound_of(res)
        k = np.arange(1, res.steps + 1)
        ax.semilogy(
            k, bound, "--", color=ax.lines[-1].get_color(), lw=1, label=f"{legend}, {label}"
        )
        ax.semilogy(
            np.arange(1, res.steps + 1),
            median_error(res),
            ":",
            color=ax.lines[-2].get_color(),
            lw=1,
            label=f"median error {label}",
        )
    # below the axes: the labels are long, and inside they covered the curves (and ran off the
    # left edge of the figure)
    ax.legend(fontsize="x-small", ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.16))
    ax.set_title(title)
    first = next(iter(results.values()))
    hdr = [
        f"{first.runs} Monte Carlo runs; RMSE over runs, CRLB bound sqrt(mean tr J_acc^-1) "
        "of the estimator flown"
    ]
    return save_png(run, fig, f"{key}.png"), rmse_curves(run, f"{key}.csv", results, header=hdr)


def _sim_params(res, **extra) -> dict:
    return {"runs": res.runs, "steps": res.steps, "planner": res.planner, "seed": res.seed, **extra}


# -- Fig. 12 ----------------------------------------------------------------------------------
def fig12(run) -> list[Record]:
    sc = run.scenario("paper-2uav")
    opts, label, notes = dcag_model(run, 2)
    dc = run.simulate(sc, "dcag", opts, label=f"{label} M=2")
    st = run.simulate(sc, "straight", label="straight M=2")
    b = median_run(dc)
    recs = []
    # (a) paths
    img, data = _paths_panel(
        run,
        dc,
        b,
        "fig12a",
        f"(a) {label} paths, 2 UAVs",
        f"{label}, run with the median final error of {dc.runs}",
    )
    sep = np.hypot(*(dc.positions[:, :, 0] - dc.positions[:, :, 1]).transpose(2, 0, 1))
    sep_mean = sep.mean(axis=0)
    k_sep = int(np.argmax(sep_mean))
    r_end = np.mean([_ranges(dc, i) for i in range(dc.runs)], axis=0)
    recs.append(
        Record(
            key="fig12a",
            title="Fig. 12(a): DCAG paths, 2 UAVs",
            caption=_CAP12,
            image=img,
            data=data,
            params=_sim_params(dc, shown_run=int(dc.run_index[b])),
            notes=notes,
            claims=[
                claim(
                    "UAVs fly apart first, then toward the target",
                    "separation grows, then the UAVs close in",
                    f"mean separation peaks at {fmt(sep_mean[k_sep])} m at step "
                    f"{k_sep} (start {fmt(sep_mean[0])} m); final mean ranges "
                    f"{', '.join(fmt(v) for v in r_end)} m (R_l = {fmt(sc.constraints.r_low)} m)",
                    AtLeast(
                        2.0,
                        partly=1.0,
                        quantity="min(peak / start separation, "
                        "smallest start range / largest final range)",
                    ),
                    [float(sep_mean[k_sep]), k_sep, r_end],
                    judged=min(
                        float(sep_mean[k_sep] / sep_mean[0]),
                        float(_ranges(dc, 0, 0).min() / r_end.max()),
                    ),
                ),
            ],
        )
    )
    # (b) subtended angle
    from ..plots.sim import plot_subtended

    fig, ax = figure()
    plot_subtended(dc, ax=ax)
    ax.set_title(f"(b) subtended angle, {label}, mean of {dc.runs} runs")
    img = save_png(run, fig, "fig12b.png")
    phi = np.rad2deg(dc.subtended[:, 0])
    data = write_csv(
        run,
        "fig12b.csv",
        {
            "step": np.arange(1, dc.steps + 1),
            "phi12_deg": phi,
            "rmse_m": dc.rmse,
            "median_error_m": median_error(dc),
        },
    )
    near = np.abs(phi - 90.0) <= 5.0
    k90 = int(np.argmax(near)) + 1 if near.any() else None
    k90s = first_step(near)
    stays = f"and stays from step {k90s}" if k90s else "not to the end"
    med = median_error(dc)
    k_half = int(np.argmax(med <= 0.5 * med[0])) + 1 if np.any(med <= 0.5 * med[0]) else None
    recs.append(
        Record(
            key="fig12b",
            title="Fig. 12(b): subtended angle phi_12",
            caption=_CAP12,
            image=img,
            data=data,
            params=_sim_params(dc, tolerance_deg=5.0),
            claims=[
                claim(
                    "phi_12 reaches pi/2",
                    "after about 80 steps",
                    (
                        f"within 5 deg of 90 deg at step {k90} ({stays}); "
                        if k90
                        else "never within 5 deg of 90 deg; "
                    )
                    + f"final {fmt(phi[-1])} deg",
                    Between(
                        60,
                        100,
                        1,
                        math.inf,
                        quantity="first step with the mean phi_12 within 5 deg of 90 (0: never)",
                    ),
                    [k90, k90s],
                    judged=0 if k90 is None else k90,
                ),
                claim(
                    "error falls sharply",
                    "after about the 15th step",
                    f"median error halves by step {k_half if k_half else 'never'}",
                    Between(
                        5,
                        25,
                        1,
                        math.inf,
                        quantity="step at which the median error halves (0: never)",
                    ),
                    k_half,
                    judged=0 if k_half is None else k_half,
                ),
            ],
        )
    )
    # (c) straight-line paths
    bs = median_run(st)
    img, data = _paths_panel(
        run,
        st,
        bs,
        "fig12c",
        "(c) straight-line paths, 2 UAVs",
        f"straight line, median-error run of {st.runs}",
    )
    phi_st = np.rad2deg(st.subtended[:, 0])
    recs.append(
        Record(
            key="fig12c",
            title="Fig. 12(c): straight-line paths",
            caption=_CAP12,
            image=img,
            data=data,
            params=_sim_params(st, shown_run=int(st.run_index[bs])),
            claims=[
                claim(
                    "each UAV flies directly toward the estimate",
                    "-",
                    f"final mean phi_12 {fmt(phi_st[-1])} deg (DCAG {fmt(phi[-1])} deg)",
                    Measurement(),
                    float(phi_st[-1]),
                )
            ],
        )
    )
    # (d) RMSE
    img, data = _rmse_panel(
        run, {label: dc, "straight": st}, "fig12d", f"(d) RMSE over {dc.runs} runs, 2 UAVs"
    )
    t_dc, t_st = geo_mean(dc.rmse), geo_mean(st.rmse)
    b_dc, b_st = bound_of(dc)[0], bound_of(st)[0]
    m_dc, m_st = geo_mean(median_error(dc)), geo_mean(median_error(st))
    recs.append(
        Record(
            key="fig12d",
            title="Fig. 12(d): RMSE, DCAG vs straight line",
            caption=_CAP12,
            image=img,
            data=data,
            params=_sim_params(dc),
            claims=[
                claim(
                    "optimized paths reduce the error; straight line large and uncertain",
                    "DCAG clearly below the straight line",
                    f"RMSE (geometric mean over the steps) {fmt(t_dc)} m vs "
                    f"{fmt(t_st)} m ({fmt(t_st / t_dc)} x); median error {fmt(m_dc)} m vs "
                    f"{fmt(m_st)} m; final RMSE {fmt(dc.final_rmse)} m vs {fmt(st.final_rmse)} m",
                    AtLeast(
                        1.2, partly=1.0, quantity="RMSE straight / RMSE DCAG (geometric means)"
                    ),
                    [t_dc, t_st, m_dc, m_st],
                    judged=t_st / t_dc,
                ),
                claim(
                    "final CRLB bound (of the estimator flown)",
                    "-",
                    f"{fmt(b_dc[-1])} m vs {fmt(b_st[-1])} m ({bound_of(dc)[1]})",
                    Measurement(),
                    [float(b_dc[-1]), float(b_st[-1])],
                ),
            ],
        )
    )
    return recs


# -- Fig. 14 ----------------------------------------------------------------------------------
def fig14(run) -> list[Record]:
    scw = run.scenario("paper-3uav-wind")
    sc = run.scenario("paper-3uav")
    opts, label, notes = dcag_model(run, 3)
    dw = run.simulate(scw, "dcag", opts, label=f"{label} M=3 wind")
    d0 = run.simulate(sc, "dcag", opts, label=f"{label} M=3")
    b = median_run(dw)
    img, data = _paths_panel(
        run,
        dw,
        b,
        "fig14a",
        f"(a) {label} paths in wind, 3 UAVs",
        f"{label} with wind, median-error run of {dw.runs}",
    )
    v0t = sc.swarm.speed * sc.swarm.dt
    h = dw.headings[:, 1:]
    planned = dw.positions[:, :-1] + v0t * np.stack([np.cos(h), np.sin(h)], -1)
    q = dw.positions[:, 1:] - planned
    qn = np.hypot(q[..., 0], q[..., 1])
    w = scw.wind
    recs = [
        Record(
            key="fig14a",
            title="Fig. 14(a): DCAG paths with wind disturbance",
            caption=_CAP14,
            image=img,
            data=data,
            notes=notes,
            params=_sim_params(
                dw,
                shown_run=int(dw.run_index[b]),
                wind_mean=w.mean,
                wind_gain=w.gain,
                wind_direction_deg=w.direction_deg,
                scale_length=w.scale_length,
            ),
            claims=[
                claim(
                    "UAVs cannot reach the planned waypoints",
                    "displaced by the wind (eq. 44)",
                    f"mean displacement from the planned waypoint {fmt(qn.mean())} m per step "
                    f"(max {fmt(qn.max())} m; step v0 T = {fmt(v0t)} m)",
                    AtLeast(
                        0.1,
                        partly=0.02,
                        quantity="mean displacement per step / step length v0 T",
                    ),
                    [float(qn.mean()), float(qn.max())],
                    judged=float(qn.mean() / v0t),
                )
            ],
        )
    ]
    img, data = _rmse_panel(
        run,
        {f"{label} wind": dw, f"{label} no wind": d0},
        "fig14b",
        f"(b) RMSE with and without wind, {dw.runs} runs",
    )
    tw, tn = geo_mean(dw.rmse), geo_mean(d0.rmse)
    mw, mn = geo_mean(median_error(dw)), geo_mean(median_error(d0))
    ratio = mw / mn
    recs.append(
        Record(
            key="fig14b",
            title="Fig. 14(b): RMSE with and without disturbance",
            caption=_CAP14,
            image=img,
            data=data,
            params=_sim_params(dw),
            claims=[
                claim(
                    "error with disturbance",
                    "slightly higher than without",
                    f"RMSE (geometric mean over the steps) {fmt(tw)} m vs {fmt(tn)} m; median "
                    f"error {fmt(mw)} m vs {fmt(mn)} m ({fmt(ratio)} x)",
                    Between(
                        1.05,
                        1.5,
                        1.0,
                        3.0,
                        quantity="median error with wind / without (geometric means)",
                    ),
                    [tw, tn, mw, mn],
                    judged=ratio,
                )
            ],
        )
    )
    return recs


# -- extra: accumulated vs instantaneous -------------------------------------------------------
def objective(run) -> list[Record]:
    sc = run.scenario("paper-3uav")
    inst = run.simulate(sc, "crto", label="CRTO M=3")
    acc = run.simulate(sc, "crto", {"objective": "accumulated"}, label="CRTO accumulated M=3")
    img, data = _rmse_panel(
        run,
        {"instantaneous": inst, "accumulated": acc},
        "extra_objective",
        f"CRTO objective, 3 UAVs, {inst.runs} runs",
    )
    ti, ta = geo_mean(inst.rmse), geo_mean(acc.rmse)
    bi, ba = float(bound_of(inst)[0][-1]), float(bound_of(acc)[0][-1])
    mi, ma = geo_mean(median_error(inst)), geo_mean(median_error(acc))
    return [
        Record(
            key="objective",
            title="Extra: CRTO with the instantaneous vs the accumulated objective",
            caption="tr CRLB of J(k+1) alone (the paper's eq. 37) against J_acc(k) + J(k+1) "
            "(Dogancay 2012), same runs, fast solver.",
            image=img,
            data=data,
            group="extra",
            params=_sim_params(inst, solver="fast"),
            claims=[
                claim(
                    "final CRLB bound (of the estimator flown)",
                    "-",
                    f"instantaneous {fmt(bi)} m, accumulated {fmt(ba)} m",
                    Measurement(),
                    [bi, ba],
                ),
                claim(
                    "RMSE, geometric mean over the steps (median error)",
                    "-",
                    f"instantaneous {fmt(ti)} m "
                    f"({fmt(mi)} m), accumulated {fmt(ta)} m ({fmt(ma)} m)",
                    Measurement(),
                    [ti, ta, mi, ma],
                ),
            ],
        )
    ]
