"""``testbed plan`` and ``testbed plan-bench``: tables, figure, database and clear errors."""

import typer
from helpers import box_world
from typer.testing import CliRunner

from testbed.cli.plan import register


def test_plan_command_writes_a_figure(tmp_path):
    world_file = box_world().save(tmp_path / "box.yaml")
    app = typer.Typer()
    register(app)
    out = tmp_path / "plan.png"
    result = CliRunner().invoke(
        app,
        ["plan", str(world_file), "--time-limit", "1", "--out", str(out)],
        env={"COLUMNS": "200"},
    )
    assert result.exit_code == 0, result.output
    assert out.stat().st_size > 0
    for word in ("shortest", "risk-aware", "grid optimum", "exact"):
        assert word in result.output
    bad = CliRunner().invoke(app, ["plan", str(world_file), "--start", "3,2", "--goal", "9,4"])
    assert bad.exit_code == 2 and "in collision" in bad.output
    bad = CliRunner().invoke(app, ["plan", str(world_file), "--cost", "missing.npy"])
    assert bad.exit_code == 2 and "cost" in bad.output


def test_plan_bench_command(tmp_path):
    world_file = box_world().save(tmp_path / "box.yaml")
    app = typer.Typer()
    register(app)
    out = tmp_path / "bench"
    args = [
        "plan-bench",
        str(world_file),
        "--planners",
        "bit_star",
        "--runs",
        "1",
        "--time-limit",
        "0.2",
        "--out",
        str(out),
    ]
    result = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert (out / "benchmark.db").is_file()
    assert "bit_star" in result.output and "Planner Arena" in result.output
    bad = CliRunner().invoke(app, [*args[:2], "--planners", "prm"])
    assert bad.exit_code == 2 and "unknown planner" in bad.output
    bad = CliRunner().invoke(app, [*args[:2], "--pairs", "7"])
    assert bad.exit_code == 2 and "no pair" in bad.output
