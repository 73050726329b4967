"""Scenarios: presets carry the paper's numbers, TOML round trip, change by copy, clear errors."""

import numpy as np
import pytest

from aoaswarm.sim import PRESETS, Scenario, load_scenario, preset, validate_scenario


def test_presets_have_the_paper_numbers():
    sc2, sc3, scw = (preset(n) for n in ("paper-2uav", "paper-3uav", "paper-3uav-wind"))
    assert set(PRESETS) == {"paper-2uav", "paper-3uav", "paper-3uav-wind"}
    np.testing.assert_array_equal(sc2.swarm.positions, [[-9600, -5000], [-10000, -5000]])
    np.testing.assert_array_equal(
        sc3.swarm.positions, [[-9600, -5000], [-10000, -5000], [-10000, -5400]]
    )
    for sc in (sc2, sc3, scw):
        np.testing.assert_allclose(sc.swarm.headings, np.pi / 2)
        assert sc.swarm.speed == 100.0
        assert sc.swarm.u_max == pytest.approx(np.deg2rad(15.0))
        assert sc.noise.a == 0.01 and sc.noise.samples == 50
        c = sc.constraint_set()
        assert (c.r_low, c.r_high, c.c_low) == (1000.0, 20000.0, 200.0)
        assert sc.emitter.position == (0.0, 0.0) and sc.emitter.motion == "static"
        assert sc.runs == 1000
        # ours, chosen by measurement (BENCHMARKS.md): the EKF with the scatter of the samples
        assert sc.estimator.kind == "ekf" and sc.estimator.scatter
    assert not sc3.wind.enabled and scw.wind.enabled
    w = scw.wind_model()
    assert (w.mean, w.gain) == (20.0, 10.0)
    assert w.direction == pytest.approx(np.pi / 4)
    # ours: V defaults to the UAV speed
    assert w.airspeed == 100.0 and w.scale_length == 533.0


def test_unknown_preset_lists_the_valid_ones():
    with pytest.raises(ValueError, match="paper-2uav, paper-3uav, paper-3uav-wind"):
        preset("paper-9uav")


def test_toml_round_trip(tmp_path):
    sc = preset("paper-3uav-wind").with_updates({"comms.loss_prob": 0.25, "planner.name": "crto"})
    path = tmp_path / "s.toml"
    path.write_text(sc.to_toml())
    back = load_scenario(path)
    assert back == sc


def test_minimal_toml_uses_defaults(tmp_path):
    path = tmp_path / "mini.toml"
    path.write_text(
        "steps = 7\n[swarm]\nstart = [[-5000, 0], [-5000, 800]]\nheadings_deg = [0, 10]\n"
    )
    sc = load_scenario(path)
    assert sc.name == "mini" and sc.steps == 7 and sc.n_uavs == 2
    np.testing.assert_allclose(sc.swarm.headings, np.deg2rad([0.0, 10.0]))
    assert sc.estimator.kind == "ekf" and sc.planner.name == "straight"


def test_with_updates_copies_and_validates():
    sc = preset("paper-2uav")
    sc2 = sc.with_updates(runs=200, steps=150, **{"wind.enabled": True})
    assert (sc2.runs, sc2.steps, sc2.wind.enabled) == (200, 150, True)
    assert (sc.runs, sc.steps, sc.wind.enabled) == (1000, 200, False)  # unchanged
    with pytest.raises(ValueError, match=r"swarm\.speed"):
        sc.with_updates({"swarm.speed": -3.0})
    with pytest.raises(ValueError, match=r"wind\.nonsense: unknown field"):
        sc.with_updates({"wind.nonsense": 1})
    with pytest.raises(ValueError, match="`nope` is not a scenario section"):
        sc.with_updates({"nope.x": 1})


def test_scenario_is_frozen():
    sc = preset("paper-2uav")
    with pytest.raises(ValueError):
        sc.runs = 3  # pydantic frozen model


def _write(tmp_path, text):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


BAD = [
    # (TOML text, field named in the message)
    ('[swarm]\nstart = [[-5000, 0]]\nspeed = "fast"\n', r"swarm\.speed.*valid number"),
    ("[swarm]\nstart = [[-5000, 0]]\nspeed = -100.0\n", r"swarm\.speed.*greater than 0"),
    ("[swarm]\nstart = []\n", r"swarm\.start.*at least one UAV"),
    ("[swarm]\nstart = [[-500, 0]]\n", r"swarm\.start: UAV 1 starts 500\.0 m .*r_low"),
    ("[swarm]\nstart = [[-5000, 0], [-5000, 150]]\n", r"swarm\.start: UAVs 1 and 2 .*c_low"),
    ("[swarm]\nstart = [[-5000, 0]]\n[noise]\nsamples = 0\n", r"noise\.samples"),
    ('[swarm]\nstart = [[-5000, "a"]]\n', r"swarm\.start\[0\]\[1\]"),
    ("steps = 1.5\n[swarm]\nstart = [[-5000, 0]]\n", r"steps.*valid integer"),
    ("[swarm]\nstart = [[-5000, 0]]\nheadings_deg = [0, 1, 2]\n", r"swarm\.headings_deg"),
    ("[swarm]\nstart = [[-5000, 0]]\n[comms]\nloss_prob = 1.0\n", r"comms\.loss_prob"),
    ("[swarm]\nstart = [[-5000, 0]]\n[constraints]\nr_high = 10.0\n", r"constraints\.r_high"),
    ("runs = 3\n", r"swarm: Field required"),
    ("[swarm\nstart = 1\n", r"not valid TOML"),
]


@pytest.mark.parametrize(("text", "field"), BAD)
def test_invalid_scenarios_name_the_field_and_file(tmp_path, text, field):
    path = _write(tmp_path, text)
    with pytest.raises(ValueError, match=field) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert msg.startswith(str(path)) and "\n" not in msg


def test_python_construction_errors_name_the_field():
    with pytest.raises(ValueError, match=r"swarm\.start"):
        validate_scenario({"swarm": {"start": [[0.0, 0.0]]}})
    with pytest.raises(ValueError):  # pydantic's own error is a ValueError too
        Scenario(swarm={"start": [[0.0, 10.0]]})


def test_cli_invalid_scenario_exits_2_with_one_line(tmp_path, capsys):
    from aoaswarm.cli.main import main

    path = _write(tmp_path, "[swarm]\nstart = [[-5000, 0]]\nspeed = -1.0\n")
    assert main(["simulate", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "swarm.speed" in err[0] and str(path) in err[0]
    assert main(["simulate", "--preset", "paper-2uav", "--set", "swarm.n_headings=0"]) == 2
    assert "swarm.n_headings" in capsys.readouterr().err


def test_shipped_example_scenario_loads():
    from importlib.resources import as_file, files

    with as_file(files("aoaswarm") / "scenarios" / "example.toml") as path:
        sc = load_scenario(path)
    assert sc.name == "example-lossy-comms" and sc.n_uavs == 3
    assert sc.comms.loss_prob == 0.2 and sc.estimator.distributed and sc.wind.enabled
