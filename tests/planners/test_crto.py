"""CRTO heading optimization: solvers against each other and against a naive brute force.

States are seeded; every tolerance is the issue's bar (fast within 0.1 % of the exhaustive
optimum on >= 99 % of 1000 states, evolutionary within 1 % on >= 95 %).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import aoaswarm as aw
from aoaswarm.core import fisher
from aoaswarm.core.angles import wrap_pi
from aoaswarm.dynamics import Constraints, advance, candidate_headings, total_violation
from aoaswarm.planners.base import PlanningContext, SwarmView
from aoaswarm.planners.crto import CRTOPlanner, HeadingSolution, optimize_headings
from aoaswarm.planners.safety import covariance_from_info

NOISE = aw.RangeDependentNoise(a=0.01, snr0=10.0, r0=1000.0)


def make_context(n_headings=31, **constraints) -> PlanningContext:
    return PlanningContext(
        speed=100.0,
        dt=1.0,
        constraints=Constraints(**constraints),
        noise=NOISE,
        samples=50,
        n_headings=n_headings,
    )


def random_states(rng, B, M):
    """Swarm states around an estimate near the origin.

    Ranges 1-4 km, a quarter of the UAVs within 200 m of R_l = 1 km (the range constraint
    binds: UAVs want to close in); 40 % of the states have the UAVs clustered within a few
    hundred metres (the collision constraint c_l = 200 m binds for some).
    """
    est = rng.normal(0.0, 200.0, (B, 2))
    r = np.where(
        rng.random((B, M)) < 0.25,
        rng.uniform(1000.0, 1200.0, (B, M)),
        rng.uniform(1000.0, 4000.0, (B, M)),
    )
    th = rng.uniform(-np.pi, np.pi, (B, M))
    pos = est[:, None, :] + np.stack([r * np.cos(th), r * np.sin(th)], axis=-1)
    cluster = rng.random(B) < 0.4
    near = pos[:, :1, :] + rng.normal(0.0, 200.0, (B, M, 2))
    pos = np.where(cluster[:, None, None], near, pos)
    head = rng.uniform(-np.pi, np.pi, (B, M))
    return pos, head, est


def comms_states(rng, B, M):
    """UAVs 0.6-0.75 km from a common centre, pairs up to 1.5 km apart, for c_h = 1.5 km."""
    est = rng.normal(0.0, 200.0, (B, 2))
    r = rng.uniform(2000.0, 5000.0, B)
    th = rng.uniform(-np.pi, np.pi, B)
    centre = est + np.stack([r * np.cos(th), r * np.sin(th)], axis=-1)
    rad = rng.uniform(600.0, 750.0, (B, M))
    ang = rng.uniform(-np.pi, np.pi, (B, M))
    pos = centre[:, None, :] + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=-1)
    head = rng.uniform(-np.pi, np.pi, (B, M))
    return pos, head, est


#: (M, n_headings, states with default constraints, states with c_h = 1.5 km); 1000 in all
GROUPS = ((2, 31, 234, 100), (3, 21, 233, 100), (4, 11, 233, 100))


@pytest.fixture(scope="module")
def solved():
    """Exhaustive, fast, evolutionary solutions and a random pick on the 1000 states."""
    rng = np.random.default_rng(20240501)
    out = []
    for M, n, n_default, n_comms in GROUPS:
        for kind, B, ctx in (
            ("default", n_default, make_context(n)),
            ("comms", n_comms, make_context(n, c_high=1500.0)),
        ):
            pos, head, est = (random_states if kind == "default" else comms_states)(rng, B, M)
            ex = optimize_headings(pos, head, est, ctx, solver="exhaustive")
            fa = optimize_headings(pos, head, est, ctx, solver="fast")
            ga = optimize_headings(
                pos, head, est, ctx, solver="evolutionary", rng=np.random.default_rng(M)
            )
            out.append(dict(M=M, ctx=ctx, pos=pos, head=head, est=est, ex=ex, fa=fa, ga=ga))
    return out


def reaches(sol: HeadingSolution, ref: HeadingSolution, rtol: float) -> np.ndarray:
    """Per state: same (least) violation as ``ref`` and criterion within ``rtol`` of it."""
    same_v = sol.violation <= ref.violation * (1 + 1e-9) + 1e-9
    return same_v & (sol.value <= ref.value * (1.0 + rtol))


def test_states_exercise_the_constraints(solved):
    # the comparison must include states where the constraints bind: the constrained optimum
    # differs from the optimum without constraints, or no joint candidate is feasible
    n_total = sum(g["ex"].feasible.size for g in solved)
    n_infeasible = sum(int((~g["ex"].feasible).sum()) for g in solved)
    n_binding = 0
    for g in solved:
        free = make_context(
            g["ctx"].n_headings, r_low=1e-3, r_high=1e9, c_low=1e-3, c_high=1e9 + 1.0
        )
        un = optimize_headings(g["pos"], g["head"], g["est"], free, solver="exhaustive")
        n_binding += int((g["ex"].feasible & np.any(un.index != g["ex"].index, axis=-1)).sum())
    assert n_total == 1000
    assert 50 <= n_infeasible <= 400, n_infeasible
    assert n_binding >= 50, (n_binding, n_infeasible)


def test_fast_reaches_exhaustive_optimum(solved):
    ok = np.concatenate([reaches(g["fa"], g["ex"], 1e-3) for g in solved])
    assert ok.mean() >= 0.99, f"fast within 0.1 % on only {ok.mean():.1%}"
    # fast never beats the exact optimum (sanity of both)
    for g in solved:
        fa, ex = g["fa"], g["ex"]
        assert np.all(fa.violation >= ex.violation - 1e-9)
        same = fa.violation == ex.violation
        assert np.all(fa.value[same] >= ex.value[same] * (1 - 1e-12))


def test_evolutionary_within_one_percent(solved):
    ok = np.concatenate([reaches(g["ga"], g["ex"], 1e-2) for g in solved])
    assert ok.mean() >= 0.95, f"evolutionary within 1 % on only {ok.mean():.1%}"


def test_bar_is_discriminative(solved):
    # a uniformly random joint candidate meets the 1 % bar far less often (about 40 % here),
    # so passing the two tests above says something about the solvers
    rng = np.random.default_rng(7)
    hits = []
    for g in solved:
        B, M = g["head"].shape
        n = g["ctx"].n_headings
        cand = candidate_headings(g["head"], u_max=g["ctx"].constraints.u_max, n_headings=n)
        pick = rng.integers(0, n, (B, M))
        u = np.take_along_axis(cand, pick[..., None], axis=-1)[..., 0]
        nxt = advance(g["pos"], u, speed=100.0, dt=1.0)
        v = total_violation(nxt, g["est"], g["ctx"].constraints)
        f = fisher.trace_crlb(nxt, g["est"], NOISE, samples=50)
        hits.append((v <= g["ex"].violation + 1e-9) & (f <= g["ex"].value * 1.01))
    assert np.concatenate(hits).mean() < 0.8


def test_feasible_whenever_a_feasible_set_exists(solved):
    for g in solved:
        c = g["ctx"].constraints
        for sol in (g["ex"], g["fa"], g["ga"]):
            nxt = advance(g["pos"], sol.headings, speed=100.0, dt=1.0)
            viol = total_violation(nxt, g["est"], c)
            np.testing.assert_allclose(sol.violation, viol, rtol=1e-9, atol=1e-9)
            assert np.all(viol[g["ex"].feasible] == 0.0)
            assert np.array_equal(sol.feasible, sol.violation == 0.0)
            # turn limit: every chosen heading is within u_max of the current one
            turn = np.abs(wrap_pi(sol.headings - g["head"]))
            assert np.all(turn <= c.u_max * (1 + 1e-12))


def test_reported_value_is_the_crlb_at_the_next_positions(solved):
    for g in solved:
        sol = g["fa"]
        nxt = advance(g["pos"], sol.headings, speed=100.0, dt=1.0)
        ref = fisher.trace_crlb(nxt, g["est"], NOISE, samples=50)
        np.testing.assert_allclose(sol.value, ref, rtol=1e-10)


def naive_optimum(pos, head, est, ctx, criterion, prior=None, variance_term=True):
    """Brute force with itertools and the public fisher / dynamics functions (one state)."""
    M = pos.shape[0]
    cand = candidate_headings(head, u_max=ctx.constraints.u_max, n_headings=ctx.n_headings)
    best = None
    for combo in itertools.product(range(ctx.n_headings), repeat=M):
        u = cand[np.arange(M), list(combo)]
        nxt = advance(pos, u, speed=ctx.speed, dt=ctx.dt)
        J = fisher.fim(nxt, est, ctx.noise, samples=ctx.samples, variance_term=variance_term)
        if prior is not None:
            J = J + prior
        key = (float(total_violation(nxt, est, ctx.constraints)), fisher.criterion_of(J, criterion))
        if best is None or key < best[0]:
            best = (key, combo)
    return best


@pytest.mark.parametrize("criterion", ["trace", "det", "max_eig"])
@pytest.mark.parametrize("variance_term", [True, False])
def test_exhaustive_matches_naive_brute_force(criterion, variance_term):
    rng = np.random.default_rng(11)
    ctx = make_context(7, c_high=1500.0)
    pos, head, est = comms_states(rng, 6, 3)
    sol = optimize_headings(
        pos, head, est, ctx, solver="exhaustive", criterion=criterion, variance_term=variance_term
    )
    for b in range(6):
        (v, f), _ = naive_optimum(pos[b], head[b], est[b], ctx, criterion, None, variance_term)
        assert sol.violation[b] == pytest.approx(v, rel=1e-9, abs=1e-9)
        assert sol.value[b] == pytest.approx(f, rel=1e-9)


def test_accumulated_objective_uses_the_prior():
    rng = np.random.default_rng(3)
    ctx = make_context(9)
    pos, head, est = random_states(rng, 5, 2)
    J_next = fisher.fim(advance(pos, head, speed=100.0, dt=1.0), est, NOISE, samples=50)
    # a strong prior along x: the best next geometry then adds information along y
    prior = np.zeros((5, 2, 2))
    prior[:, 0, 0] = 50.0 * np.trace(J_next, axis1=-2, axis2=-1)
    prior[:, 1, 1] = 1e-3 * prior[:, 0, 0]
    acc = optimize_headings(
        pos, head, est, ctx, solver="exhaustive", objective="accumulated", prior_info=prior
    )
    inst = optimize_headings(pos, head, est, ctx, solver="exhaustive")
    for b in range(5):
        (_, f), _ = naive_optimum(pos[b], head[b], est[b], ctx, "trace", prior[b])
        assert acc.value[b] == pytest.approx(f, rel=1e-9)
    assert np.any(acc.index != inst.index)
    fast = optimize_headings(
        pos, head, est, ctx, solver="fast", objective="accumulated", prior_info=prior
    )
    np.testing.assert_allclose(fast.value, acc.value, rtol=1e-3)


def test_least_violation_fallback():
    # two UAVs 100 m apart heading at each other: every candidate violates c_l = 200 m
    ctx = make_context(5)
    pos = np.array([[[-3000.0, 0.0], [-3000.0, 100.0]]])
    head = np.array([[np.pi / 2, -np.pi / 2]])
    est = np.zeros((1, 2))
    ga = {"rng": np.random.default_rng(0)}
    for solver, kw in (("exhaustive", {}), ("fast", {}), ("evolutionary", ga)):
        sol = optimize_headings(pos, head, est, ctx, solver=solver, **kw)
        (v, _), _ = naive_optimum(pos[0], head[0], est[0], ctx, "trace")
        assert not sol.feasible[0]
        assert sol.violation[0] == pytest.approx(v, rel=1e-9)


def test_exhaustive_refuses_large_joint_spaces():
    ctx = make_context(31)
    pos = np.array([[[-3000.0 + 300 * i, 0.0] for i in range(5)]])
    with pytest.raises(
        ValueError, match=r"exhaustive CRTO refuses 31\^5 = 28,629,151 joint candidates"
    ):
        optimize_headings(pos, np.zeros((1, 5)), np.zeros((1, 2)), ctx, solver="exhaustive")
    with pytest.raises(ValueError, match=r"`max_joint` = 100"):
        optimize_headings(
            pos[:, :2], np.zeros((1, 2)), np.zeros((1, 2)), ctx, solver="exhaustive", max_joint=100
        )


def test_determinism_and_batching():
    rng = np.random.default_rng(5)
    ctx = make_context(15)
    pos, head, est = random_states(rng, 12, 3)
    a = optimize_headings(pos, head, est, ctx, solver="evolutionary", rng=np.random.default_rng(9))
    b = optimize_headings(pos, head, est, ctx, solver="evolutionary", rng=np.random.default_rng(9))
    assert np.array_equal(a.headings, b.headings) and np.array_equal(a.value, b.value)
    f1 = optimize_headings(pos, head, est, ctx, solver="fast")
    f2 = optimize_headings(pos, head, est, ctx, solver="fast", rng=np.random.default_rng(1))
    assert np.array_equal(f1.headings, f2.headings)  # fast uses no randomness
    # batched equals looped (fast and exhaustive treat states independently)
    for solver in ("fast", "exhaustive"):
        whole = optimize_headings(pos, head, est, ctx, solver=solver)
        for i in range(12):
            one = optimize_headings(pos[i], head[i], est[i], ctx, solver=solver)
            assert one.headings.shape == (3,) and one.value.shape == ()
            assert np.array_equal(one.headings, whole.headings[i])


def test_fast_scales_to_eight_uavs():
    # gap vs the best of many random restarts (exhaustive infeasible: 31^8 = 8.5e11)
    rng = np.random.default_rng(8)
    ctx = make_context(31)
    pos, head, est = random_states(rng, 25, 8)
    fast = optimize_headings(pos, head, est, ctx, solver="fast")
    ref = optimize_headings(
        pos, head, est, ctx, solver="fast", rng=rng, options={"random_starts": 48}
    )
    ok = reaches(fast, ref, 5e-3)
    assert ok.mean() >= 0.95, f"fast within 0.5 % of the reference on only {ok.mean():.1%}"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"solver": "simplex"}, r"`solver` must be one of"),
        ({"criterion": "trace_crlb"}, r"`criterion` must be one of"),
        ({"objective": "accumulated"}, r"needs `prior_info`"),
        ({"solver": "evolutionary"}, r"needs `rng`"),
        ({"n_headings": 0}, r"`n_headings` must be a positive integer"),
        ({"options": {"population": 10}}, r"unknown option 'population' for solver 'fast'"),
        ({"rng": 3}, r"`rng` must be a numpy.random.Generator"),
    ],
)
def test_bad_arguments(kwargs, match):
    ctx = make_context(5)
    pos = np.array([[[0.0, 2000.0], [300.0, 2000.0]]])
    with pytest.raises(ValueError, match=match):
        optimize_headings(pos, np.zeros((1, 2)), np.zeros((1, 2)), ctx, **kwargs)


def test_bad_inputs():
    ctx = make_context(5)
    pos = np.array([[[0.0, 2000.0], [300.0, 2000.0]]])
    with pytest.raises(ValueError, match=r"`positions` contains NaN"):
        optimize_headings(pos * np.nan, np.zeros((1, 2)), np.zeros((1, 2)), ctx)
    with pytest.raises(ValueError, match=r"`headings` must have shape \(\.\.\., 2\)"):
        optimize_headings(pos, np.zeros((1, 3)), np.zeros((1, 2)), ctx)
    with pytest.raises(ValueError, match=r"do not broadcast"):
        optimize_headings(np.repeat(pos, 3, 0), np.zeros((3, 2)), np.zeros((4, 2)), ctx)
    with pytest.raises(ValueError, match=r"`context` must be a PlanningContext"):
        optimize_headings(pos, np.zeros((1, 2)), np.zeros((1, 2)), {"speed": 100})


# -- the planner -------------------------------------------------------------------------


def test_planner_accepts_cli_string_options():
    p = CRTOPlanner(
        solver="exhaustive",
        objective="accumulated",
        criterion="det",
        n_headings="11",
        compute_delay_s="2.5",
        comms_latency_s="0.5",
        variance_term="false",
    )
    assert (p.solver, p.objective, p.criterion, p.n_headings) == (
        "exhaustive",
        "accumulated",
        "det",
        11,
    )
    assert p.variance_term is False
    assert p.decision_delay(make_context()) == pytest.approx(3.0)
    assert p.centralized and p.name == "crto" and not p.per_run_rng
    g = CRTOPlanner(solver="evolutionary", population="20", generations="10")
    assert g.per_run_rng and g.solver_options == {"population": 20, "generations": 10}


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"solver": "brute"}, r"`solver` must be one of"),
        ({"compute_delay_s": "slow"}, r"`compute_delay_s` must be a number"),
        ({"comms_latency_s": "-1"}, r"`comms_latency_s` must be finite and non-negative"),
        ({"n_headings": "3.5"}, r"`n_headings` must be a positive integer"),
        ({"variance_term": "maybe"}, r"`variance_term` must be true or false"),
        ({"generations": "5"}, r"unknown CRTO option 'generations'; valid: objective, "),
    ],
)
def test_planner_rejects_bad_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CRTOPlanner(**kwargs)


def test_planner_plans_within_the_turn_limit():
    rng = np.random.default_rng(2)
    ctx = make_context(31)
    pos, head, est = random_states(rng, 6, 3)
    view = SwarmView(positions=pos, headings=head, estimate=est, info=np.zeros((6, 2, 2)))
    p = CRTOPlanner()
    p.reset(batch=6, n_uavs=3, context=ctx)
    u = p.plan(view, ctx, rng)
    assert u.shape == (6, 3)
    assert np.all(np.abs(wrap_pi(u - head)) <= ctx.constraints.u_max * (1 + 1e-12))
    # the safe planner (default) is optimize_headings on the fallback tables, the estimate
    # margin from view.info (zero information here: the margin cap)
    cov = covariance_from_info(view.info)
    ref = optimize_headings(pos, head, est, ctx, solver="fast", safety=True, cov=cov)
    np.testing.assert_array_equal(u, ref.headings)
    assert p.decision_time_s > 0.0
    off = CRTOPlanner(safety="off")
    off.reset(batch=6, n_uavs=3, context=ctx)
    ref = optimize_headings(pos, head, est, ctx, solver="fast")
    np.testing.assert_array_equal(off.plan(view, ctx, rng), ref.headings)
    # accumulated objective reads view.info
    acc = CRTOPlanner(objective="accumulated", solver="exhaustive", n_headings=7)
    info = np.broadcast_to(np.diag([1e3, 1e-3]), (6, 2, 2))
    u2 = acc.plan(SwarmView(positions=pos, headings=head, estimate=est, info=info), ctx, rng)
    ref2 = optimize_headings(
        pos,
        head,
        est,
        ctx,
        solver="exhaustive",
        n_headings=7,
        objective="accumulated",
        prior_info=info,
        safety=True,
        cov=covariance_from_info(info),
    )
    np.testing.assert_array_equal(u2, ref2.headings)


def test_measured_compute_delay():
    ctx = make_context(31)
    p = CRTOPlanner(compute_delay_s="measured", comms_latency_s=0.25)
    with pytest.raises(ValueError, match=r"needs the number of UAVs"):
        p.decision_delay(ctx)
    p.reset(batch=1, n_uavs=4, context=ctx)
    d = p.decision_delay(ctx)
    assert 0.25 < d < 0.25 + 1.0  # a fast decision for 4 UAVs takes milliseconds
    assert p.decision_delay(ctx) == d  # cached
    with pytest.raises(ValueError, match=r"refuses 31\^5"):
        CRTOPlanner(solver="exhaustive").reset(batch=1, n_uavs=5, context=ctx)


@pytest.mark.parametrize("criterion", ["trace", "det", "max_eig"])
def test_hot_path_criterion_equals_fisher(criterion):
    from aoaswarm.planners.crto.base import criterion_of_sums

    rng = np.random.default_rng(4)
    C = rng.uniform(0.1, 2.0, 500)
    ang = rng.uniform(-np.pi, np.pi, 500)
    R = C * rng.uniform(0.0, 1.0, 500)
    R[:20] = C[:20]  # singular: |Z| = C
    X, Y = R * np.cos(ang), R * np.sin(ang)
    got = criterion_of_sums(C, X, Y, criterion)
    want = fisher.criterion_from_sums(C, X, Y, criterion)
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    assert np.isinf(got[:20]).all()
    np.testing.assert_allclose(got[~np.isinf(want)], want[~np.isinf(want)], rtol=1e-12)


def test_accumulated_planner_tolerates_infinite_information():
    rng = np.random.default_rng(6)
    ctx = make_context(9)
    pos, head, est = random_states(rng, 3, 2)
    info = np.zeros((3, 2, 2))
    info[1] = np.inf  # singular estimator covariance in run 1
    p = CRTOPlanner(objective="accumulated", solver="exhaustive")
    u = p.plan(SwarmView(positions=pos, headings=head, estimate=est, info=info), ctx, rng)
    cov = covariance_from_info(info)  # no usable covariance in either run: the margin cap
    inst = optimize_headings(pos, head, est, ctx, solver="exhaustive", safety=True, cov=cov)
    np.testing.assert_array_equal(u, inst.headings)
