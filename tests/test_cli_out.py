"""``flatnav run --out DIR``: a folder that holds a flight is refused, or replaced with
``--force``, never appended to (flatnav_app/cli.py)."""
import json

from conftest import FIXTURES
from flatnav_app.cli import main as flatnav_main
from services.mcap_log import read_log


def _run(out, *extra):
    return flatnav_main(["run", "--inproc", "--quiet", "--no-report", "--scenario",
                         str(FIXTURES / "short.toml"), "--out", str(out), *extra])


def test_a_folder_holding_a_flight_is_refused_then_replaced_with_force(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "plan.json").write_text("{}")      # flatnav plan's output is not a flight
    (out / "notes.txt").write_text("mine")
    assert _run(out) == 0
    first = read_log(out / "flight.mcap").records
    capsys.readouterr()
    # an earlier flight's files, as a flight with restarts leaves them
    (out / "sim.log").write_text("the earlier flight's log\n")
    (out / "flight.part1.mcap").write_bytes(b"an earlier recorder's second part")
    metrics = (out / "metrics.json").read_text()
    assert _run(out) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds a flight" in err[0] and "--force" in err[0]
    assert (out / "metrics.json").read_text() == metrics          # untouched
    assert (out / "sim.log").exists() and (out / "flight.part1.mcap").exists()
    assert _run(out, "--force") == 0
    assert not (out / "sim.log").exists() and not (out / "flight.part1.mcap").exists()
    assert json.loads((out / "metrics.json").read_text())["phase"] == "done"
    assert len(read_log(out / "flight.mcap").records) == len(first)   # one flight, not two
    assert (out / "plan.json").read_text() == "{}" and (out / "notes.txt").read_text() == "mine"
