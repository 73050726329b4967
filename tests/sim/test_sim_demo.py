"""``aoaswarm demo`` runs the 2-UAV preset (straight line, and CRTO where installed)."""

from aoaswarm.cli import demo
from aoaswarm.cli.main import main
from aoaswarm.sim import load_results


def test_demo_simulates_the_2uav_preset(tmp_path, capsys):
    # the simulation part of the demo (the static figures are tested in tests/cli)
    out = tmp_path / "out"
    out.mkdir()
    sims, files = demo._simulations(out, runs=2, steps=4, progress=False)
    planners = demo.demo_planners()
    assert planners[0] == "straight" and list(sims) == planners
    for name in planners:
        res, path = sims[name]
        assert res.runs == 2 and res.steps == 4 and res.planner == name
        back = load_results(path)
        assert back.scenario.name == "paper-2uav" and back.planner == name
        for kind in ("paths", "rmse", "subtended"):
            assert (out / f"sim_{name}_{kind}.png").read_bytes()[:4] == b"\x89PNG"
    assert str(out / "sim_rmse.png") in files and (out / "sim_rmse.png").exists()
    assert "final RMSE" in demo._sim_line("straight", sims["straight"][0])
    assert main(["demo", "--out", str(out), "--runs", "0"]) == 2
    assert "--runs: must be >= 1" in capsys.readouterr().err
