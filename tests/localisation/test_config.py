"""MCL parameters: nav2's names and defaults, errors that name the field."""

import pytest

from testbed.localisation.config import GLOBAL_LOCALISATION, MCLConfig
from worlds import InputError
from worlds.config import from_mapping


@pytest.mark.parametrize(
    ("values", "field"),
    [
        ({"min_particles": 0}, "mcl.min_particles"),
        ({"max_particles": -5}, "mcl.max_particles"),
        ({"min_particles": 600, "max_particles": 500}, "mcl.max_particles"),
        ({"alpha3": -0.1}, "mcl.alpha3"),
        ({"z_hit": 0.0, "z_rand": 0.0}, "mcl.z_rand"),
        ({"sigma_hit": 0.0}, "mcl.sigma_hit"),
        ({"pf_err": 1.5}, "mcl.pf_err"),
        ({"recovery_alpha_slow": 0.1, "recovery_alpha_fast": 0.001}, "mcl.recovery_alpha_fast"),
        ({"resampler": "roulette"}, "mcl.resampler"),
        ({"estimate": "mode"}, "mcl.estimate"),
        ({"squash_factor": 0.0}, "mcl.squash_factor"),
        ({"max_beams": 2.5}, "mcl.max_beams"),
        ({"selective_resampling": "yes"}, "mcl.selective_resampling"),
        ({"laser_max_dist": 2.0}, "mcl.laser_max_dist"),  # unknown key
    ],
)
def test_bad_config_names_the_field(values, field):
    with pytest.raises(InputError) as err:
        from_mapping(MCLConfig, values)
    assert err.value.field == field


def test_from_mapping_sets_parameters_and_keeps_defaults():
    cfg = from_mapping(MCLConfig, {"max_particles": 3000, "pf_z": 3.0, "resampler": "residual"})
    assert (cfg.max_particles, cfg.pf_z, cfg.resampler) == (3000, 3.0, "residual")
    assert cfg.min_particles == 500 and cfg.alpha1 == 0.2 and cfg.z_hit == 0.5


def test_global_localisation_preset_turns_recovery_on():
    assert GLOBAL_LOCALISATION.recovery and GLOBAL_LOCALISATION.estimate == "cluster"
    assert not MCLConfig().recovery
