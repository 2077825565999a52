"""The generated reference: every spec field and every CLI option has a description, and the
check that says so finds one that does not."""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path

import typer

from worlds.config import stage

REPO = Path(__file__).resolve().parents[1]


def _reference():
    spec = importlib.util.spec_from_file_location("gen_reference", REPO / "docs/gen_reference.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


reference = _reference()


def test_every_spec_field_has_a_description():
    fields = list(reference.spec_fields())
    assert {"seed", "lidar.max_range_m", "mcl.max_particles", "planner.weight"} <= {
        f.name for f in fields
    }
    assert [f.name for f in fields if not f.doc] == []


def test_every_cli_command_and_option_has_a_description():
    rows = list(reference.cli_options())
    assert {"testbed compare", "testbed sweep", "testbed world list"} <= {r.command for r in rows}
    assert [(r.command, r.name) for r in rows if not r.doc] == []


def test_a_field_or_option_without_a_description_is_found():
    @stage("toy")
    class Toy:
        """A toy stage.

        Args:
            range_m: How far (m).
        """

        range_m: float = 1.0
        undocumented: int = 2

    fields = {f.name: f for f in reference.spec_fields(Toy)}
    assert fields["range_m"].doc == "How far (m)." and fields["range_m"].unit == "m"
    assert fields["undocumented"].doc == ""
    assert dataclasses.is_dataclass(Toy)

    app = typer.Typer()

    @app.command()
    def run(
        documented: int = typer.Option(1, help="Has help."), bare: int = typer.Option(2)
    ) -> None:
        """Run."""

    rows = {r.name: r for r in reference.cli_options(typer.main.get_command(app), "toy")}
    assert rows["--documented"].doc == "Has help."
    assert rows["--bare"].doc == ""


def test_the_spec_page_lists_each_field_once_with_its_default():
    page = reference.spec_page()
    assert page.count("| `lidar.max_range_m` |") == 1
    assert "| `seed` | `int` | `0` |" in page
