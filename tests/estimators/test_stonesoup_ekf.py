"""EKF agreement with Stone Soup's ExtendedKalmanUpdater + Cartesian2DToBearing.

Stone Soup's bearing model has no analytic Jacobian: ``NonLinearModel.jacobian`` takes a
forward difference with step ``delta_k = 1e8 * spacing(x_k)``, replaced by ``1e-8`` where
that is below ``1e-8`` (which includes every *negative* coordinate, whose spacing is
negative). The error of one Jacobian entry is bounded by

    |dH_k| <= 2 eps_phi / delta_k + delta_k / (2 r^2)

(rounding of the two bearings, each accurate to ``eps_phi``, a few ulp of pi after Stone
Soup's modulo; plus truncation, ``|d^2 phi / dx_k^2| <= 1/r^2``). With ``|H| = 1/r`` that is
a relative error ``eps_H``. Perturbing ``H`` by ``eps_H |H|`` changes the gain
``K = P H^T / (H P H^T + R)`` relatively by at most ``3 cond(P) eps_H`` and the covariance
decrement ``K S K^T`` by twice that, so one update must agree to ``10 cond(P) eps_H``
relative to the increments (a factor ~2 margin). The tests check the premise (Stone Soup's
Jacobian is within the bound of ours) and then the updates. With our model
(:class:`aoaswarm.stonesoup.RangeDependentBearing`, analytic Jacobian, range-dependent noise)
Stone Soup's EKF agrees with ours to rounding.
"""

from datetime import datetime, timedelta

import numpy as np
import pytest

import aoaswarm as aw
from aoaswarm.estimators import EKF, measure

ss_nonlinear = pytest.importorskip("stonesoup.models.measurement.nonlinear")
from stonesoup.models.transition.linear import (  # noqa: E402
    CombinedLinearGaussianTransitionModel,
    ConstantVelocity,
)
from stonesoup.predictor.kalman import ExtendedKalmanPredictor  # noqa: E402
from stonesoup.types.angle import Bearing  # noqa: E402
from stonesoup.types.array import CovarianceMatrix, StateVector  # noqa: E402
from stonesoup.types.detection import Detection  # noqa: E402
from stonesoup.types.hypothesis import SingleHypothesis  # noqa: E402
from stonesoup.types.prediction import GaussianStatePrediction  # noqa: E402
from stonesoup.types.state import GaussianState  # noqa: E402
from stonesoup.updater.kalman import ExtendedKalmanUpdater  # noqa: E402

from aoaswarm.stonesoup import RangeDependentBearing, RangeDependentEKFUpdater  # noqa: E402

NOISE = aw.RangeDependentNoise()
N = 50
T0 = datetime(2020, 1, 1)
#: accuracy of one bearing evaluated by Stone Soup (atan2 then (x + pi) % 2pi - pi): 4 ulp(pi)
EPS_PHI = 4 * np.spacing(np.pi)


def _ss_delta(xs):
    d = 1e8 * np.spacing(np.asarray(xs, dtype=np.float64))
    return np.where(d < 1e-8, 1e-8, d)


def _eps_h(pos, sensor):
    """Relative FD-Jacobian error bound of Stone Soup at position ``pos`` (module docstring)."""
    r = np.hypot(*(np.asarray(pos) - sensor))
    d = _ss_delta(pos)
    return float(np.max(2 * EPS_PHI / d + d / (2 * r * r)) * r)


def _model(sensor, R, ndim=2, mapping=(0, 1)):
    return ss_nonlinear.Cartesian2DToBearing(
        ndim_state=ndim,
        mapping=mapping,
        noise_covar=CovarianceMatrix([[R]]),
        translation_offset=StateVector(sensor),
    )


def _ss_update(x, P, sensor, z, R, ndim=2, mapping=(0, 1), t=T0):
    model = _model(sensor, R, ndim, mapping)
    pred = GaussianStatePrediction(StateVector(x), CovarianceMatrix(P), timestamp=t)
    det = Detection(StateVector([Bearing(z)]), measurement_model=model, timestamp=t)
    post = ExtendedKalmanUpdater(measurement_model=None).update(SingleHypothesis(pred, det))
    return np.asarray(post.state_vector, dtype=float).ravel(), np.asarray(post.covar, float)


@pytest.mark.parametrize(
    "x, sensor",
    [
        (np.array([5300.0, 6200.0]), np.array([1000.0, 2500.0])),  # positive: delta ~ 1e-4 m
        (np.array([300.0, -200.0]), np.array([-4000.0, 1500.0])),  # negative y: delta = 1e-8 m
    ],
)
def test_one_update_matches_stonesoup(x, sensor):
    P = np.array([[4e5, 1e5], [1e5, 2e5]])
    truth = x + np.array([400.0, -300.0])
    z = float(aw.angles.bearing(sensor[None], truth)[0])
    R = float(NOISE.variance(np.hypot(*(x - sensor)))) / N
    xs, Ps = _ss_update(x, P, sensor, z, R)

    f = EKF()
    post = f.update(f.initialize(x, P), sensor[None], [z], NOISE, samples=N)
    eps = _eps_h(x, sensor)

    # premise: Stone Soup's finite-difference Jacobian is within the bound of the analytic one
    model = _model(sensor, R)
    H_ss = model.jacobian(GaussianState(StateVector(x), CovarianceMatrix(P))).ravel()
    d = x - sensor
    H = np.array([-d[1], d[0]]) / (d @ d)
    assert np.max(np.abs(H_ss - H)) <= eps * np.linalg.norm(H)

    tol = 10 * np.linalg.cond(P) * eps
    dx_ours, dx_ss = post.x[0] - x, xs - x
    dP_ours, dP_ss = post.P[0] - P, Ps - P
    assert np.max(np.abs(dx_ours - dx_ss)) <= tol * np.max(np.abs(dx_ss))
    assert np.max(np.abs(dP_ours - dP_ss)) <= 2 * tol * np.max(np.abs(dP_ss))
    # the check is not vacuous: ~1e-6 relative where Stone Soup steps 1e-4 m, a few per cent
    # where its step falls back to 1e-8 m (negative coordinates)
    assert tol < 0.1


def run_cv_track(ss_updates, K=200):
    """Our EKF and a Stone Soup filter on one 200-step track; worst gaps in std devs.

    Constant-velocity emitter, three circling sensors, 3 sequential bearing updates per step.
    ``ss_updates(xs, Ps, sensors, z, t)`` does Stone Soup's three updates (state order
    (x, vx, y, vy)) and returns the posterior. Returns ``(worst_x, worst_p, our_state,
    truth_K)``: the largest gaps of mean and covariance relative to Stone Soup's posterior
    standard deviations over all steps, our final state and the final truth.
    """
    rng = np.random.default_rng(11)
    q, dt = 0.05, 1.0
    v = np.array([5.0, 3.0])
    truth = np.array([6000.0, 7000.0]) + np.arange(K + 1)[:, None] * dt * v
    ang = np.array([0.3, 2.4, 4.4])

    def sensors_at(k):
        a = ang + 0.015 * k
        return np.array([6000.0, 7000.0]) + 4000.0 * np.stack([np.cos(a), np.sin(a)], -1)

    x0 = np.array([6200.0, 6850.0, 2.0, 4.0])
    P0 = np.diag([300.0**2, 300.0**2, 10.0**2, 10.0**2])
    f = EKF("cv", process_noise=q)
    st = f.initialize(x0, P0)
    perm = [0, 2, 1, 3]  # ours -> Stone Soup
    trans = CombinedLinearGaussianTransitionModel([ConstantVelocity(q), ConstantVelocity(q)])
    predictor = ExtendedKalmanPredictor(trans)
    ss = GaussianState(StateVector(x0[perm]), CovarianceMatrix(P0[np.ix_(perm, perm)]), T0)
    worst_x, worst_p = 0.0, 0.0
    for k in range(1, K + 1):
        S = sensors_at(k)
        z = measure(S, truth[k], NOISE, samples=N, rng=rng).mean
        st = f.update(f.predict(st, dt), S, z, NOISE, samples=N)
        t = T0 + timedelta(seconds=k * dt)
        ss = predictor.predict(ss, timestamp=t)
        xs, Ps = np.asarray(ss.state_vector, float).ravel(), np.asarray(ss.covar, float)
        xs, Ps = ss_updates(xs, Ps, S, z, t)
        ss = GaussianState(StateVector(xs), CovarianceMatrix(Ps), t)
        ours_x, ours_P = st.x[0][perm], st.P[0][np.ix_(perm, perm)]
        sd = np.sqrt(np.diag(Ps))
        worst_x = max(worst_x, float(np.max(np.abs(ours_x - xs) / sd)))
        worst_p = max(worst_p, float(np.max(np.abs(ours_P - Ps) / np.outer(sd, sd))))
    return worst_x, worst_p, st, np.r_[truth[K], v]


@pytest.mark.slow
def test_200_step_cv_track_matches_stonesoup():
    """Stone Soup's own bearing model (finite-difference Jacobian) on the 200-step track.

    All coordinates stay positive, so Stone Soup's step is ~1e-4 m and eps_H ~ 1e-7.
    Per-update discrepancies of ``10 cond(P) eps_H`` relative to the increments are damped by
    the (stable) filter; we allow their sum over all 600 updates, relative to the posterior
    standard deviations.
    """
    eps_sum = 0.0

    def updates(xs, Ps, S, z, t):
        nonlocal eps_sum
        for j in range(3):
            R = float(NOISE.variance(np.hypot(*(xs[[0, 2]] - S[j])))) / N
            eps_sum += 10 * np.linalg.cond(Ps[np.ix_([0, 2], [0, 2])]) * _eps_h(xs[[0, 2]], S[j])
            xs, Ps = _ss_update(xs, Ps, S[j], z[j], R, ndim=4, mapping=(0, 2), t=t)
        return xs, Ps

    worst_x, worst_p, st, truth = run_cv_track(updates)
    assert eps_sum < 1e-2  # the bound is meaningful (well below one standard deviation)
    assert worst_x <= eps_sum
    assert worst_p <= 2 * eps_sum
    # the filter tracked: final error a few standard deviations at most
    err = st.x[0] - truth
    assert np.all(np.abs(err) < 5 * np.sqrt(np.diag(st.P[0])))


def _rd_update(updater, x, P, sensor, z, t, ndim, mapping, **kw):
    pred = GaussianState(StateVector(x), CovarianceMatrix(P), timestamp=t)
    model = RangeDependentBearing(
        ndim_state=ndim,
        mapping=mapping,
        translation_offset=StateVector(sensor),
        noise=NOISE,
        samples=N,
    )
    det = Detection(StateVector([Bearing(z)]), measurement_model=model, timestamp=t)
    post = updater.update(SingleHypothesis(pred, det), **kw)
    return np.asarray(post.state_vector, float).ravel(), np.asarray(post.covar, float)


@pytest.mark.slow
@pytest.mark.parametrize("which", ["RangeDependentEKFUpdater", "ExtendedKalmanUpdater"])
def test_200_step_track_stonesoup_ekf_equals_ours(which):
    """Stone Soup's EKF with our model against ours on the 200-step track of
    run_cv_track (CV emitter, three circling sensors).

    With the analytic Jacobian both filters do the same arithmetic up to the covariance
    form (ours: Joseph; Stone Soup: P - K S K^T), so they agree to rounding: 1e-9 of the
    posterior standard deviations (Stone Soup's own finite-difference model: within its
    bound of ~1e-3 there).
    """
    if which == "RangeDependentEKFUpdater":
        updater, told = RangeDependentEKFUpdater(measurement_model=None), False
    else:  # Stone Soup's own updater, told the state of the noise
        updater, told = ExtendedKalmanUpdater(measurement_model=None), True

    def updates(xs, Ps, S, z, t):
        for j in range(3):
            pred = GaussianState(StateVector(xs), CovarianceMatrix(Ps), timestamp=t)
            kw = {"noise_state": pred} if told else {}
            xs, Ps = _rd_update(updater, xs, Ps, S[j], z[j], t, 4, (0, 2), **kw)
        return xs, Ps

    worst_x, worst_p, st, truth = run_cv_track(updates)
    assert worst_x < 1e-9 and worst_p < 1e-9, (worst_x, worst_p)
    assert np.all(np.abs(st.x[0] - truth) < 5 * np.sqrt(np.diag(st.P[0])))
