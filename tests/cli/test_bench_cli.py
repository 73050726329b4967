"""``aoaswarm bench --uavs`` reaches the benchmarks that sweep the swarm size."""

import json

from aoaswarm.cli.main import main
from aoaswarm.experiments.bench import accepts


def test_uavs_option_reaches_crto(capsys):
    assert main(["bench", "crto", "--quick", "--uavs", "3", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["crto"]
    assert rows and {row["uavs"] for row in rows} == {3}


def test_uavs_option_only_where_accepted():
    assert accepts("crto", "uavs")
    assert not accepts("fisher", "uavs")


def test_bad_uavs_range_is_one_line_exit_2(capsys):
    assert main(["bench", "crto", "--quick", "--uavs", "9..2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "uavs" in err[0]
