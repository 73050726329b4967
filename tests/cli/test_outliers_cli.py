"""``simulate`` reports outlier bearings (issue 17 item 5) in --json and in the text summary."""

import json

from aoaswarm.cli.main import main


def _simulate(capsys, tmp_path, *extra, scenario=("--preset", "paper-3uav")):
    rc = main(
        [
            "simulate",
            *scenario,
            "--planner",
            "straight",
            "--runs",
            "4",
            "--seed",
            "17",
            "--out",
            str(tmp_path / "o"),
            "--no-plots",
            "--quiet",
            *extra,
        ]
    )
    assert rc == 0
    return capsys.readouterr()


def test_text_summary_says_no_outlier_was_flagged(tmp_path, capsys):
    cap = _simulate(capsys, tmp_path, "--steps", "20")
    line = [x for x in cap.out.splitlines() if x.startswith("outlier bearings")]
    assert len(line) == 1 and "none flagged" in line[0] and "1% expected" in line[0]


def test_stuck_sensor_is_named_in_text_and_json(tmp_path, capsys):
    toml = tmp_path / "stuck.toml"
    main(["simulate", "--preset", "paper-3uav", "--print-scenario"])
    text = capsys.readouterr().out
    assert text.count("sensor = []\n") == 1
    fault = 'sensor = [{uav = 3, kind = "stuck", step = 20}]\n'
    toml.write_text(text.replace("sensor = []\n", fault))
    cap = _simulate(capsys, tmp_path, "--steps", "130", "--json", scenario=[str(toml)])
    out = json.loads(cap.out)["outliers"]
    assert out["applies"] and 3 in out["inconsistent_uavs"]
    assert out["uavs"][2]["first_step_median"] > 20
    cap = _simulate(capsys, tmp_path, "--steps", "130", scenario=[str(toml)])
    line = next(x for x in cap.out.splitlines() if x.startswith("outlier bearings"))
    assert "UAV 3 in" in line and "do not reject" in line


def test_ple_says_it_cannot_tell(tmp_path, capsys):
    cap = _simulate(capsys, tmp_path, "--steps", "5", "--set", "estimator.kind=ple", "--json")
    out = json.loads(cap.out)["outliers"]
    assert out["applies"] is False and out["inconsistent_uavs"] is None and "ple" in out["why"]
