"""Fig. 13 (a-c): three UAVs, two typical path shapes and the RMSE of DCAG, CRTO (with and
without the central decision delay) and the straight line; (d) is
:func:`aoaswarm.experiments.figures_timing.fig13d`.
"""

from __future__ import annotations

import numpy as np

from .figures_base import Record, claim
from .figures_common import fmt, geo_mean, median_error
from .figures_learning import dcag_model
from .figures_sim import _CAP13, CRTO_DELAY_S, _paths_panel, _ranges, _rmse_panel, _sim_params
from .verdicts import AtLeast, AtMost, Measurement


# -- Fig. 13 ----------------------------------------------------------------------------------
def _shape_runs(result) -> tuple[int, int]:
    """Runs whose final ranges are the most equal and the most unequal (one UAV closest)."""
    r = np.array([_ranges(result, b) for b in range(result.runs)])
    spread = (r.max(axis=1) - r.min(axis=1)) / r.mean(axis=1)
    order = np.argsort(spread, kind="stable")
    return int(order[0]), int(order[-1])


def _final_angles(result, b: int) -> np.ndarray:
    from ..sim.results import subtended_angles

    return np.rad2deg(subtended_angles(result.positions[b, -1], result.emitter[b, -1]))


def fig13(run) -> list[Record]:
    from ..core import geometry
    from ..sim.results import pair_labels

    sc = run.scenario("paper-3uav")
    opts, label, notes = dcag_model(run, 3)
    dc = run.simulate(sc, "dcag", opts, label=f"{label} M=3")
    cr = run.simulate(sc, "crto", label="CRTO M=3")
    crd = run.simulate(sc, "crto", {"compute_delay_s": CRTO_DELAY_S}, label="CRTO 2 s M=3")
    st = run.simulate(sc, "straight", label="straight M=3")
    recs = []
    ba, bb = _shape_runs(dc)
    noise = sc.noise_model()
    for letter, b, paper in (
        ("a", ba, "ranges almost equal after ~75 steps; phi_12 = pi/3 or 2pi/3 (Corollary 2)"),
        ("b", bb, "UAV3 much closer than the others; phi_13 = phi_23 = pi/2"),
    ):
        r = _ranges(dc, b)
        ang = _final_angles(dc, b)
        opt = geometry.optimal_angles(r, noise)
        from ..sim.results import subtended_angles

        opt_pos = r[:, None] * np.stack([np.cos(opt.angles), np.sin(opt.angles)], -1)
        opt_ang = np.rad2deg(subtended_angles(opt_pos, np.zeros(2)))
        img, data = _paths_panel(
            run,
            dc,
            b,
            f"fig13{letter}",
            f"({letter}) {label} paths, 3 UAVs (run {int(dc.run_index[b])})",
            f"{label}; run with the {'most' if letter == 'a' else 'least'} equal final ranges",
        )
        labs = pair_labels(3)
        closest = int(np.argmin(r)) + 1
        recs.append(
            Record(
                key=f"fig13{letter}",
                title=f"Fig. 13({letter}): path shape {letter} of 3 UAVs",
                caption=_CAP13,
                image=img,
                data=data,
                notes=notes if letter == "a" else [],
                params=_sim_params(dc, shown_run=int(dc.run_index[b])),
                claims=[
                    claim(
                        "final geometry",
                        paper,
                        f"ranges {', '.join(fmt(v) for v in r)} m "
                        f"(closest UAV {closest}); angles "
                        + ", ".join(
                            f"phi_{p.replace('-', '')} {fmt(v)}"
                            for p, v in zip(labs, ang, strict=True)
                        )
                        + " deg",
                        Measurement("the shape of one typical run; the next row compares it"),
                        [r, ang],
                    ),
                    claim(
                        "angles vs the closed-form optimum at these ranges (DESIGN 5)",
                        "the paths follow the angle criterion",
                        ", ".join(
                            f"{fmt(v)} vs {fmt(o)}" for v, o in zip(ang, opt_ang, strict=True)
                        )
                        + f" deg ({opt.case})",
                        AtMost(
                            15.0,
                            partly=30.0,
                            quantity="largest |angle - optimum| (sorted pairs)",
                            unit="deg",
                        ),
                        [ang, opt_ang],
                        judged=float(np.max(np.abs(np.sort(ang) - np.sort(opt_ang)))),
                    ),
                ],
            )
        )
    res = {label: dc, "CRTO": cr, f"CRTO {CRTO_DELAY_S:g} s delay": crd, "straight": st}
    img, data = _rmse_panel(run, res, "fig13c", f"(c) RMSE over {dc.runs} runs, 3 UAVs")
    tails = {k: geo_mean(v.rmse) for k, v in res.items()}
    meds = {k: geo_mean(median_error(v)) for k, v in res.items()}
    txt = "; ".join(f"{k} {fmt(tails[k])} m (median {fmt(meds[k])} m)" for k in res)
    recs.append(
        Record(
            key="fig13c",
            title="Fig. 13(c): RMSE of DCAG, CRTO and straight line",
            caption=_CAP13,
            image=img,
            data=data,
            params=_sim_params(dc, crto_solver="fast", crto_delay_s=CRTO_DELAY_S),
            claims=[
                claim(
                    "DCAG lower RMSE than CRTO (undelayed)",
                    "DCAG < CRTO < straight line",
                    "RMSE, geometric mean over the steps: " + txt,
                    AtMost(
                        0.9,
                        partly=1.1,
                        quantity="RMSE DCAG / RMSE CRTO (partly: equal within 10 %)",
                    ),
                    tails,
                    judged=tails[label] / tails["CRTO"],
                ),
                claim(
                    f"DCAG lower RMSE than CRTO with its {CRTO_DELAY_S:g} s central delay",
                    "CRTO's central decision takes 'more than 2 seconds' (sec. IV)",
                    f"DCAG {fmt(tails[label])} m vs CRTO {CRTO_DELAY_S:g} s delay "
                    f"{fmt(tails[f'CRTO {CRTO_DELAY_S:g} s delay'])} m "
                    f"({fmt(tails[label] / tails[f'CRTO {CRTO_DELAY_S:g} s delay'])} x)",
                    AtMost(0.9, partly=1.1, quantity="RMSE DCAG / RMSE delayed CRTO"),
                    tails,
                    judged=tails[label] / tails[f"CRTO {CRTO_DELAY_S:g} s delay"],
                ),
                claim(
                    "straight line unstable, decreasing",
                    "straight line worst",
                    f"straight {fmt(tails['straight'])} m vs the worse optimized "
                    f"{fmt(max(tails[label], tails['CRTO']))} m",
                    AtLeast(
                        1.2,
                        partly=1.0,
                        quantity="RMSE straight / max(RMSE DCAG, RMSE CRTO)",
                    ),
                    tails["straight"],
                    judged=tails["straight"] / max(tails[label], tails["CRTO"]),
                ),
            ],
        )
    )
    from .figures_timing import fig13d

    recs.extend(fig13d(run))
    return recs
