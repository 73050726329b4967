"""Findings of the report: where the paper does not hold or needed a correction (DESIGN 14).

Each :class:`Finding` states what we found, the number that shows it (with the run or the
command that measured it) and the test that fails if it stops being true (a pytest node
id). Numbers measured in *this* run are filled in by :func:`findings` from the manifest;
the others are the recorded measurements of BENCHMARKS.md and the paper-mode training
study (``python -m aoaswarm.experiments.paper_training``), each with its command.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .figures_common import fmt


@dataclass(frozen=True)
class Finding:
    """One finding: ``title``, ``statement``, ``numbers`` (text), ``tests`` (node ids)."""

    key: str
    title: str
    statement: str
    numbers: list[str]
    tests: list[str]
    source: str = ""
    this_run: list[str] = field(default_factory=list)


#: errata of DESIGN section 9 and the tests that check each numerically
ERRATA_TESTS = {
    "1": "tests/core/test_core_fisher.py::test_cd_form_and_eqs_13_15_agree_with_the_matrix",
    "2": "tests/core/test_core_geometry.py::test_paper_eq25_is_wrong_for_d_1_1_1p5",
    "3": "tests/core/test_core_geometry.py::test_m3_eq19_magnitudes_and_opposite_signs",
    "4": "tests/core/test_core_fisher.py::test_cd_form_and_eqs_13_15_agree_with_the_matrix",
    "5": "tests/core/test_core_fisher.py::test_fim_equals_finite_difference_gaussian_fim",
    "8": "tests/experiments/test_findings.py::test_table1_angle_columns_are_not_one_angle_wrapped",
}


def study_results() -> dict | None:
    """The committed results of the paper-mode training study
    (:data:`aoaswarm.experiments.paper_training_results.STUDY`; None if absent)."""
    try:
        from .paper_training_results import STUDY
    except ImportError:
        return None
    return STUDY


def _claims(manifest: dict) -> dict:
    out = {}
    for r in manifest.get("records", []):
        for c in r["claims"]:
            out[(r["key"], c["what"])] = c
    return out


def _this_run(manifest: dict, key: str, what_prefix: str) -> list[str]:
    rows = []
    for (k, what), c in _claims(manifest).items():
        if k == key and what.startswith(what_prefix):
            rows.append(f"this run ({k}): {c['ours']} [{c['verdict']}]")
    return rows


def findings(manifest: dict) -> list[Finding]:
    """The findings, with the numbers of this run (from ``manifest``) where it measured them."""
    errata = manifest.get("errata", {})
    e1 = errata.get("1", {})
    e2 = errata.get("2", {})
    out = [
        Finding(
            "errata",
            "Errata of the paper (DESIGN section 9)",
            "Eq. 13 is 4 det J; the tight-frame test of eq. 25 rejects valid frames (polygon "
            "inequality instead); eq. 19 gives magnitudes with opposite signs; eq. 28's c0 is "
            "2/r^2 + 1/(beta r^4); eq. 6's second term gives h_i = 2/r_i^2; the text swaps "
            "eqs. 42-43; Table 1's two angle columns are not one angle wrapped two ways.",
            [
                f"eq. 13 / det J = {fmt(e1.get('eq13_over_detJ'), 6)} (this run; 4 expected), "
                f"eq. 15 / tr J^-1 = {fmt(e1.get('eq15_over_trace'), 6)}",
                f"d = {e2.get('d')}: tight frame {e2.get('tight')}, residual "
                f"{fmt(e2.get('residual'))}; the paper's test accepts: "
                f"{e2.get('paper_test_accepts')}",
            ],
            sorted(set(ERRATA_TESTS.values())),
            "this run's errata checks (manifest 'errata')",
        ),
        Finding(
            "end_geometry",
            "Three UAVs do not end in the closed-form optimal geometry",
            "Under the paper's one-step CRTO objective the 3-UAV swarm passes through the "
            "optimal angles for its current ranges on the way in, then the last UAV reaches "
            "R_l, the optimum moves to 60/60/60 deg, and the formation stays: re-arranging on "
            "the R_l circle needs an outward excursion that the one-step objective does not "
            "repay within the mission.",
            [
                "all three pairs within 15 deg of the optimum at the end in 30 % of 30 runs "
                "(per-pair mean deviations 13.3 / 8.0 / 17.4 deg); at some step in 100-160 in "
                "93 % of runs (BENCHMARKS.md, crto)",
                "a 15 deg lag of one UAV costs 2.5-3.2 step-equivalents of trace excess and "
                "repays its 2.8 % gain only after 92-118 further steps",
            ],
            [
                "tests/planners/test_crto_closed_loop.py::test_three_uavs_end_near_the_optimal_geometry",
                "tests/planners/test_crto_closed_loop.py::"
                "test_rearranging_at_r_low_does_not_pay_within_the_mission",
            ],
            "30 runs x 160 steps, paper-3uav, ML on mean bearings",
            _this_run(manifest, "fig13a", "angles vs") + _this_run(manifest, "fig13b", "angles vs"),
        ),
        _training_finding(manifest),
        Finding(
            "straight_line",
            "With a scatter-aware estimator the straight line is no longer far worse",
            "The paper's advantage of optimized headings over the straight line holds for its "
            "localization (ML on mean bearings). An estimator that also uses the scatter of "
            "the N samples gets range information from the range-dependent variance; the "
            "straight line, which closes the range fastest, then nearly ties CRTO.",
            [
                "mean bearings (paper-2uav, 40 runs, steps 60-110): CRTO better in >= 36 of "
                "40 paired runs, median error at step 90 more than 10 x smaller",
                "with the scatter (EKF): CRTO better in 23 of 40 paired runs; final RMSE "
                "straight 0.641 m vs CRTO 0.659 m at step 200 (M = 2; BENCHMARKS.md, dcag "
                "closed loop)",
            ],
            [
                "tests/planners/test_crto_closed_loop.py::"
                "test_two_uav_rmse_converges_and_straight_line_is_far_worse",
                "tests/experiments/test_findings.py::"
                "test_straight_line_nearly_ties_crto_with_a_scatter_aware_estimator",
            ],
            "paired runs, same seeds",
            _this_run(manifest, "fig12d", "optimized paths"),
        ),
        Finding(
            "dcag_vs_crto",
            "DCAG equals, not beats, an undelayed CRTO",
            "DCAG learns CRTO's decision, so it can at best match an undelayed CRTO; it is "
            "better only because of CRTO's central decision delay, and then only in the "
            "transient.",
            [
                "DCAG / CRTO RMSE 1.06 / 1.00 (M = 2, steps 100 / 200) and 1.09 / 0.98 "
                "(M = 3); against a 5 s delayed (delay-aware, safe) CRTO 0.85 / 0.97 (M = 2) "
                "and 0.89 / 0.97 (M = 3), about 1 against 1-2 s (200 runs; BENCHMARKS.md, "
                "delayed CRTO, delay-aware)",
            ],
            [
                "tests/learning/test_learning_closed_loop.py::"
                "test_dcag_final_rmse_within_25_percent_of_undelayed_crto",
                "tests/learning/test_learning_closed_loop.py::test_a_5_s_crto_delay_is_worse_than_none",
            ],
            "200 runs x 200 steps, the presets' EKF",
            _this_run(manifest, "fig13c", "DCAG lower"),
        ),
    ]
    return out


def _training_finding(manifest: dict) -> Finding:
    study = study_results()
    nums = [
        "full reproduction: 11.7 / 12.3 deg held-out after 10000 CMA-ES generations "
        "(paper: < 1 deg; BENCHMARKS.md)",
    ]
    if study:
        q = study.get("quantization_floor_deg", {})
        nums.append(
            f"label quantization: the 73-heading full-circle grid is offset by the current "
            f"heading, which the paper's inputs do not hold: floor {fmt(q.get('73'))} deg "
            f"(measured {fmt(study.get('label_73_vs_361_deg'))} deg between 73- and "
            f"361-heading labels); 361 headings: {fmt(q.get('361'))} deg"
        )
        amb = study.get("ambiguity_73") or {}
        if amb:
            nums.append(
                f"near-ties: a joint candidate > {fmt(amb.get('spread_deg'))} deg from the "
                f"label within 0.1 % of the optimum in "
                f"{fmt(100 * amb.get('share_within_0.001', float('nan')))} % of "
                f"configurations (within 1 %: "
                f"{fmt(100 * amb.get('share_within_0.01', float('nan')))} %)"
            )
        for r in study.get("rows", []):
            unit = "epochs" if "Adam" in r["variant"] else "generations"
            stop = " (stopped at the session's time limit)" if r.get("stopped_early") else ""
            hist = {h[0]: h[1:] for h in r.get("history", [])}
            at100 = (
                f"; {', '.join(fmt(v) for v in hist[100])} deg at 100 (paper: about 5)"
                if 100 in hist
                else ""
            )
            nums.append(
                f"{r['variant']}: held-out {', '.join(fmt(v) for v in r['test_paper_deg'])} "
                f"deg (paper's loss) after {r['generations']} {unit}{stop}{at100}"
            )
        src = f"python -m aoaswarm.experiments.paper_training {study.get('command', '')}".strip()
    else:
        src = "python -m aoaswarm.experiments.paper_training (results not committed)"
    return Finding(
        "paper_training",
        "The paper's 4 x 12 network does not reach < 1 deg with evolutionary training",
        "Trained as the paper describes (inputs r, phi in both ranges, 4 x 12 hidden units, "
        "the smaller of the two deviations as loss, CMA-ES), the network stays far above the "
        "paper's < 1 deg. With 73 full-circle candidates the labels carry a 1.25 deg "
        "quantization floor (the grid is anchored at the current heading, which the inputs "
        "leave out); finer labels, scaled inputs or a 4x population do not help at equal "
        "budget; Adam on the same network and loss under-fits at 9 deg: the limit is the "
        "network with these inputs and this loss, not the evolutionary optimizer.",
        nums,
        [
            "tests/experiments/test_paper_training.py::test_quantization_floor_is_a_quarter_step",
            "tests/experiments/test_paper_training.py::"
            "test_a_predictor_of_the_exact_optimum_sits_at_the_quantization_floor",
        ],
        src,
        _this_run(manifest, "fig10", "paper mode: held-out"),
    )
