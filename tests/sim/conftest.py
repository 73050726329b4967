"""Shared fixtures of the simulator tests: small scenarios that run in well under a second."""

import matplotlib
import pytest

matplotlib.use("Agg")


@pytest.fixture
def small2():
    from aoaswarm.sim import preset

    # the presets' EKF (with the scatter of the samples), pinned here
    return preset("paper-2uav").with_updates(
        {"runs": 6, "steps": 12, "seed": 11, "estimator.kind": "ekf"}
    )


@pytest.fixture
def small3():
    from aoaswarm.sim import preset

    return preset("paper-3uav").with_updates(
        {"runs": 6, "steps": 12, "seed": 12, "estimator.kind": "ekf"}
    )
