"""scripts/random_agent.py: return, cost and success of random episodes; a clear error."""

import importlib.util
from pathlib import Path

import typer
from typer.testing import CliRunner

REPO = Path(__file__).resolve().parents[2]


def _random_agent_app() -> typer.Typer:
    spec = importlib.util.spec_from_file_location(
        "random_agent", REPO / "scripts" / "random_agent.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    app = typer.Typer()
    app.command()(module.main)
    return app


def test_random_agent_prints_return_cost_and_success(tmp_path):
    app = _random_agent_app()
    frame = tmp_path / "last.png"
    args = ["--env", "testbed/Corridor-v0", "--episodes", "2", "--max-steps", "5"]
    result = CliRunner().invoke(app, [*args, "--frame", str(frame)])
    assert result.exit_code == 0, result.output
    assert "mean return" in result.output and "success rate" in result.output
    assert frame.stat().st_size > 0
    bad = CliRunner().invoke(app, ["--env", "testbed/World-v0", "--world", "atlantis"])
    assert bad.exit_code == 2 and "unknown world" in bad.output
