"""``testbed dynamics-map``: files and summary from synthetic lanes and from UCY students003,
one line naming file and field with exit 2 for bad input, and the planner's dynamics fields in
the experiment spec."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from helpers import walker_lane
from PIL import Image
from typer.testing import CliRunner

from quality.dynamics.files import load_npz, read_cliff_csv
from testbed.cli.main import app
from testbed.experiments.spec import ExperimentConfig, load_spec
from testbed.studies.dynamics_map import run
from worlds.errors import InputError

runner = CliRunner()


def write_lanes(path, heading, first_id=0):
    t, ids, xy = walker_lane((0.0, 1.5) if heading == 0 else (8.0, 1.5), heading, 1.0, 12, 8.0,
                             first_id, np.random.default_rng(1))  # fmt: skip
    frames = np.round(t / 0.04)
    np.savetxt(path, np.column_stack([frames, ids, xy]), fmt="%.10g", delimiter="\t")
    return path


def test_cli_writes_the_map_figure_and_summary(tmp_path):
    east = write_lanes(tmp_path / "east.txt", 0.0)
    west = write_lanes(tmp_path / "west.txt", np.pi)
    out = tmp_path / "out"
    result = runner.invoke(app, ["dynamics-map", str(east), str(west), "--out", str(out)])
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    # Two recordings, same ids in both: 24 people; half the flow each way.
    assert summary["people"] == 24
    assert summary["flow_sectors"]["E"] == pytest.approx(0.5, abs=0.05)
    assert summary["flow_sectors"]["W"] == pytest.approx(0.5, abs=0.05)
    # Watched for the two spans, not the gap between them.
    spans = [np.ptp(np.loadtxt(p)[:, 0]) * 0.04 for p in (east, west)]
    assert summary["observed_s"] == pytest.approx(sum(spans))
    mod = load_npz(out / "dynamics.npz")
    csv = read_cliff_csv(out / "dynamics-cliff.csv", origin_xy=mod.origin_xy,
                         resolution_m=mod.resolution_m, shape=mod.shape)  # fmt: skip
    np.testing.assert_array_equal(csv.weights, mod.weights[..., : csv.weights.shape[-1]])
    with Image.open(out / "dynamics.png") as img:
        assert img.size[0] > 600


def test_ucy_students003_shows_the_east_west_walkway(shared_data, tmp_path):
    summary = run([shared_data / "people" / "ucy-students003.txt"], tmp_path)
    assert (summary.rows, summary.people) == (17953, 434)
    # Most of the flow runs east or west; the busiest cells lie on the walkway (y 3-9 m).
    assert summary.flow_sectors["E"] + summary.flow_sectors["W"] > 0.6
    assert all(3.0 < cell["y"] < 11.0 for cell in summary.busiest)


def test_unknown_column_is_one_line_with_file_and_field_exit_2(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("time,id,x,y,mood\n0,1,0,0,3\n")
    result = runner.invoke(app, ["dynamics-map", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and "'mood'" in lines[0], result.output


def test_bad_resolution_is_refused_exit_2(tmp_path):
    east = write_lanes(tmp_path / "east.txt", 0.0)
    result = runner.invoke(app, ["dynamics-map", str(east), "--resolution", "-1"])
    assert result.exit_code == 2 and "resolution_m" in result.output


@pytest.mark.parametrize(
    ("planner", "field"),
    [({"dynamics_weight": -1}, "planner.dynamics_weight"),
     ({"dynamics_cost": "downstream"}, "planner.dynamics_cost")],
)  # fmt: skip
def test_spec_refuses_a_negative_dynamics_weight_and_an_unknown_cost(tmp_path, planner, field):
    path = tmp_path / "exp.yaml"
    path.write_text(yaml.safe_dump({"planner": planner}))
    with pytest.raises(InputError) as err:
        load_spec(ExperimentConfig, path)
    assert err.value.field == field and err.value.source == str(path)


def test_spec_defaults_keep_dynamics_off():
    planner = ExperimentConfig().planner
    assert (planner.dynamics_weight, planner.dynamics_cost, planner.dynamics_map) == (
        0.0,
        "intensity",
        None,
    )
