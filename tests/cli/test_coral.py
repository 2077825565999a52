"""``testbed coral-eval``: the accuracy CSV, figure and classifiers, and a clear error."""

import typer
from helpers import box_world
from typer.testing import CliRunner

from testbed.cli.coral import register
from testbed.studies.coral import read_accuracy_csv

METHODS = ("coral", "p2p", "p2l", "ndt")


def test_cli_writes_accuracy_csv_and_figure(tmp_path):
    app = typer.Typer()
    register(app)
    world = box_world().save(tmp_path / "box.yaml")
    out = tmp_path / "out"
    runner = CliRunner()
    res = runner.invoke(
        app, ["--train", str(world), "--test", str(world), "--max-pairs", "4", "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    rows = read_accuracy_csv(out / "accuracy.csv")
    assert {r.pair_kind for r in rows} == {"consecutive", "distant"}
    assert {r.method for r in rows} == set(METHODS)
    assert (out / "accuracy.png").is_file()
    assert (out / "classifier-coral-consecutive.json").is_file()
    assert "balanced accuracy" in res.output
    bad = runner.invoke(app, ["--train", str(tmp_path / "missing.log.gz"), "--test", str(world)])
    assert bad.exit_code == 2
    assert "not found" in bad.output
