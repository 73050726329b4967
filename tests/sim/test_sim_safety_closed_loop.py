"""Closed loop: the safe planners keep the constraints on the true paths (issue 12).

Measured with :func:`aoaswarm.sim.evaluate_safety` (DESIGN section 12: true ranges to the true
emitter and pair distances, more than 1 m past R_l / R_h / c_l / c_h, at every step and
along the segments between steps).

- Calm air: **zero** violations for straight, CRTO (fast; exhaustive for M <= 3) and DCAG
  (the default, the bundled size-independent model, at every M; the bundled per-M model,
  ``model=improved``, at M = 2, 3),
  with the paper's localization (ML on mean bearings) and the presets' estimator (EKF with
  the sample scatter); M = 2, 3 from the presets' start, M = 5 and 8 from starts inside 1 km
  (a 400 m square and its centre; a 3 x 3 grid of 400 m without its centre, 800 m across).
- paper-3uav-wind: at least 99.9 % of run-steps clean, no pair ever below c_l / 2.
- Negative controls: the same scenarios with ``safety=off`` violate (so the tests can fail).

Sizes: the issue's 200 runs x 200 steps for every calm case except exhaustive CRTO at M = 3
(8 runs: 31^3 joint candidates per decision); 200 runs in wind too (40200 run-steps: 99.9 %
allows 40 violating ones) but 24 for exhaustive CRTO (4824 run-steps, 4 allowed; it rolls out
the outbound fallback of every joint candidate); 8 per negative control. Measured in wind at
200 runs (main f29d02f, seed 1299): straight 0.08 % of run-steps below R_l or c_l (closest pair
175 m, range 924 m; 20 s CPU), DCAG 0.02 % with the per-M net (226 m, 981 m; 15 s) and 0.05 %
with the size-independent default flown here (226 m, 942 m; main 7b7b6f1), CRTO fast 0.035 %
(226 m, 938 m; 30 s). With the compiled CRTO tables/solver and the compiled DCAG protocol a
200 x 200 calm case costs 1-27 s CPU (M = 8 CRTO fast the most; measured one by one on the
2-core VM at load ~2 beside a test run, 2026-12-17 18:30 UTC; the sum over the 28 calm
cases at 200 runs ~3 min CPU).

Known failures: none (``KNOWN`` is empty). A case found failing goes into ``KNOWN`` as a
strict xfail with its numbers here, so that it turns into a failure once fixed. The failures
of earlier commits, all fixed:

Fixed by the lead (7350dc3): DCAG at M = 5 with the paper's localization, 7/200 runs with a
pair at 109 m in steps 4-14 (the protocol's least violation summed range and pair terms, so a
poor start estimate's range margin was traded for a neighbour; now pairs first) -> 0/200.

Fixed by safedcag (planners.dcag.protocol, the priority protocol): DCAG with the per-agent
fallback filter of 9b3b024 violated in calm M = 3 (5/16 runs, 1.93 % of run-steps, range
739 m, pair 191 m), paper-3uav-wind (1/24, 0.56 % below R_l), M = 2 with the paper
localization (1/16, a fallback conflict at step 137) and did not save the unsafe M = 2
start; with the protocol all of these pass (no xfail).

Fixed by safecrto (were strict xfail on main 320d608; numbers there -> now, same seeds):

- CRTO fast, M = 8 (the 3 x 3 grid), calm: 10/16 runs (preset) and 15/16 (paper) violated
  from step ~113 (closest pair 110 m, range 842 m), 119-148 decisions with no safe joint
  candidate. The fast solver missed the feasible all-continuation joint candidate (e.g.
  preset run 0, step 109: continuation V = 0, fast V = 31 m); ``optimize_headings(...,
  continuation=...)`` now keeps the committed continuation where the solver finds nothing
  better -> 0/16, 0 unsafe decisions (preset).
- CRTO fast, M = 5, paper localization: 1/16 runs, closest pair 196 m (the same search miss,
  run 14 step 154) -> 0/16.
- straight, M = 2, paper localization: 2/16 runs, range 809 m: the 300 m cap of the range
  margin let the truth in (estimate 513 m beyond the truth at 1.8 km, 3 sigma 931 m) -> the
  uncapped near-side margin, 0/16 (worst range 1011 m). At the issue's 200 runs (seed 1202)
  the first version of that margin (r = the candidate orbit's range) still gave 2/200 runs
  (pair 147 m, range 649 m: with an uninformative estimate the margin grew with the orbit's
  range and cancelled it, and straight's summed least violation traded a pair for it); with
  r = the UAV's range and pairs first: 0/200 (worst pair 210 m, range 1011 m; 31 s wall at
  load ~18). Not flown here at 200 runs for lack of a measured budget for the whole file.
- straight in paper-3uav-wind: 1/24 runs, 0.35 % below R_l: the other UAVs' committed
  continuation was the calm orbit's extreme turn, not the outbound fallback's next turn
  (estimate errors ~1 m) -> 0/24 (worst range 1006 m).
"""

from __future__ import annotations

import numpy as np
import pytest

from aoaswarm.sim import preset, run_simulation

pytestmark = pytest.mark.slow

#: the paper's localization (ML on the mean bearings; experiments.figures_base)
PAPER = {"estimator.kind": "ml", "estimator.scatter": False}
LOCALIZATIONS = {"paper": PAPER, "preset": {}}
_C = (-10000.0, -5000.0)
STARTS = {
    5: [[-9600, -5000], [-10000, -5000], [-10000, -5400], [-9600, -5400], [-9800, -5200]],
    8: [
        [_C[0] + dx, _C[1] + dy]
        for dx in (-400.0, 0.0, 400.0)
        for dy in (-400.0, 0.0, 400.0)
        if (dx, dy) != (0.0, 0.0)
    ],
}
STEPS = 200  # the swarm reaches R_l at step ~90-110 from the paper's start
CALM_RUNS = 200
EXHAUSTIVE_M3_RUNS = 8  # 31^3 joint candidates per decision
WIND_RUNS = 200
WIND_EXHAUSTIVE_RUNS = 24  # 31^3 joint candidates, each with its outbound rollout
NEG_RUNS = 8


def scenario(m: int, *, wind: bool = False, localization: str = "preset", runs: int, seed: int):
    sc = preset("paper-3uav-wind" if wind else ("paper-2uav" if m == 2 else "paper-3uav"))
    upd = {"runs": runs, "steps": STEPS, "seed": seed, **LOCALIZATIONS[localization]}
    if m in STARTS:
        upd["swarm.start"] = STARTS[m]
    return sc.with_updates(upd)


def planners(m: int):
    """(planner, options) flown for M UAVs: CRTO exhaustive only for M <= 3; DCAG flies its
    default (the bundled size-independent model) at every M, and the bundled per-M model
    (``model=improved``) where there is one, M = 2, 3."""
    out = [("straight", {}), ("crto", {"solver": "fast"}), ("dcag", {})]
    if m <= 3:
        out += [("crto", {"solver": "exhaustive"}), ("dcag", {"model": "improved"})]
    return out


def _id(m, p, o):
    return f"M{m}-{p}" + "".join(f"-{o[k]}" for k in ("solver", "model") if k in o)


#: case id -> why it fails on main (module docstring for the numbers)
KNOWN = {}


def _param(key, *values):
    marks = [pytest.mark.xfail(reason=KNOWN[key], strict=True)] if key in KNOWN else []
    return pytest.param(*values, id=key, marks=marks)


CALM = [
    _param(f"{_id(m, p, o)}-{loc}", m, p, o, loc)
    for m in (2, 3, 5, 8)
    for p, o in planners(m)
    for loc in sorted(LOCALIZATIONS)
]


@pytest.mark.parametrize(("m", "planner", "options", "localization"), CALM)
def test_calm_air_has_no_violation(m, planner, options, localization):
    runs = EXHAUSTIVE_M3_RUNS if (m == 3 and options.get("solver") == "exhaustive") else CALM_RUNS
    sc = scenario(m, localization=localization, runs=runs, seed=1200 + m)
    res = run_simulation(sc, planner=planner, planner_options=options or None)
    sf = res.safety
    assert sf.violating_runs == 0, sf.line()
    c = sc.constraints
    assert sf.min_pair_distance_m.min() >= c.c_low - 1.0
    assert sf.min_range_m.min() >= c.r_low - 1.0


@pytest.mark.parametrize(
    ("planner", "options"),
    [_param("wind-" + _id(3, p, o)[3:], p, o) for p, o in planners(3)],
)
def test_wind_keeps_the_constraints_almost_always(planner, options):
    runs = WIND_EXHAUSTIVE_RUNS if options.get("solver") == "exhaustive" else WIND_RUNS
    sc = scenario(3, wind=True, runs=runs, seed=1299)
    res = run_simulation(sc, planner=planner, planner_options=options or None)
    sf = res.safety
    low = sf.step_flags("collision") | sf.step_flags("range_low")
    assert low.mean() <= 1e-3, sf.line()
    assert sf.min_pair_distance_m.min() >= sc.constraints.c_low / 2, sf.line()


@pytest.mark.parametrize(
    ("m", "planner", "options"),
    [
        (3, "straight", {}),
        (3, "crto", {"solver": "fast"}),
        (3, "dcag", {}),
        (5, "crto", {"solver": "fast"}),
    ],
    ids=["M3-straight", "M3-crto-fast", "M3-dcag", "M5-crto-fast"],
)
def test_negative_control_without_the_safety_layer_violates(m, planner, options):
    sc = scenario(m, runs=NEG_RUNS, seed=1300 + m)
    res = run_simulation(sc, planner=planner, planner_options={**options, "safety": "off"})
    sf = res.safety
    # the dives below R_l of issue 12's table: most runs violate
    assert sf.violating_runs >= NEG_RUNS // 2, sf.line()
    assert sf.counts["range_low"].sum() > 0
    assert np.all(np.isfinite(res.rmse))


@pytest.mark.parametrize(
    ("planner", "options"),
    [_param("unsafe-" + _id(2, p, o)[3:], p, o) for p, o in planners(2)],
)
def test_unsafe_start_is_saved_as_soon_as_possible(planner, options):
    # 2 UAVs 1.2 km from the emitter heading straight at it: with a 383 m turn radius the
    # range dips below R_l = 1 km whatever the planner does (the turn circle reaches
    # sqrt(1200^2 + 383^2) - 383 = 877 m); it must not raise, and be safe once out
    sc = preset("paper-2uav").with_updates(
        {
            "runs": 8,
            "steps": 80,
            "seed": 1400,
            "swarm.start": [[-1200.0, 0.0], [-1200.0, 400.0]],
            "swarm.headings_deg": [0.0],
        }
    )
    res = run_simulation(sc, planner=planner, planner_options=options or None)
    sf = res.safety
    v = sf.violating
    last = np.where(v.any(1), v.shape[1] - 1 - np.argmax(v[:, ::-1], axis=1), -1)
    assert np.all(last <= 12), sf.line()  # the turn away takes ~7 steps (90 deg at 15 deg)
    assert sf.counts["collision"].sum() == 0
