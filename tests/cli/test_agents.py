"""``testbed agents``: tasks, evaluate and train from the command line, and clear errors."""

import csv

import pytest
import typer
import yaml
from helpers import hide_gym_namespace
from typer.testing import CliRunner

from testbed.cli.agents import register


def _app():
    app = typer.Typer()
    register(app)
    return app


def test_tasks_and_evaluate_commands(tmp_path):
    runner = CliRunner()
    listed = runner.invoke(_app(), ["agents", "tasks"], env={"COLUMNS": "200"})
    assert listed.exit_code == 0 and "corridor" in listed.output and "warehouse" in listed.output
    out = tmp_path / "eval"
    args = ["agents", "evaluate", "--agent", "random", "--episodes", "2", "--split", "train"]
    result = runner.invoke(_app(), [*args, "--out", str(out)], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    with (out / "summary.csv").open() as f:
        (row,) = list(csv.DictReader(f))
    assert row["agent"] == "random" and row["episodes"] == "2"
    assert not (out / "curves.png").exists()
    for bad, word in (
        (["--agent", "nobody"], "unknown agent"),
        (["--task", "maze"], "unknown task"),
        (["--split", "test"], "unknown split"),
        (["--episodes", "0"], "at least 1"),
    ):
        failed = runner.invoke(_app(), ["agents", "evaluate", *bad, "--out", str(out)])
        assert failed.exit_code == 2 and word in failed.output, failed.output


@pytest.mark.slow
def test_train_then_evaluate_draws_curves(tmp_path, monkeypatch):
    pytest.importorskip("stable_baselines3")
    hide_gym_namespace(monkeypatch)
    spec = tmp_path / "train.yaml"
    spec.write_text(yaml.safe_dump({"n_steps": 64, "batch_size": 32, "n_epochs": 1}))
    run = tmp_path / "run"
    runner = CliRunner()
    args = ["agents", "train", "--config", str(spec), "--steps", "128", "--out", str(run)]
    result = runner.invoke(_app(), args)
    assert result.exit_code == 0, result.output
    assert (run / "model.zip").is_file() and yaml.safe_load((run / "config.yaml").read_text())[
        "steps"
    ] == 128
    out = tmp_path / "eval"
    args = ["agents", "evaluate", "--agent", str(run), "--episodes", "1", "--split", "train"]
    result = runner.invoke(_app(), [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert (out / "curves.png").stat().st_size > 0
    figure = tmp_path / "seeds.png"
    args = ["agents", "curves", "--run", f"ppo={run},{run}", "--out", str(figure)]
    result = runner.invoke(_app(), args)
    assert result.exit_code == 0 and "ppo (2 runs)" in result.output, result.output
    assert figure.stat().st_size > 0
    bad = runner.invoke(_app(), ["agents", "curves", "--run", "ppo=", "--out", str(figure)])
    assert bad.exit_code == 2 and "label=run" in bad.output, bad.output
    bad = runner.invoke(_app(), ["agents", "train", "--agent", "sac", "--out", str(run)])
    assert bad.exit_code == 2 and "agents.agent" in bad.output
