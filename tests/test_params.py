"""SwarmParams and ControllerGains validation: every invalid value names its field."""

import dataclasses

import numpy as np
import pytest

from swarm_env import ControllerGains, SwarmParams


def test_defaults_and_broadcast():
    p = SwarmParams(num_members=5, dim=3, mass=[1, 2, 3, 4, 5])
    assert p.mass.shape == (5,) and p.damping.shape == (5,)
    assert p.mass.flags.writeable is False
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.dim = 2  # type: ignore[misc]
    assert p.to_dict()["mass"] == [1, 2, 3, 4, 5]


@pytest.mark.parametrize(
    "kwargs, field, allowed",
    [
        ({"num_members": 1}, "num_members", ">= 2"),
        ({"num_members": 2.5}, "num_members", ">= 2"),
        ({"dim": 0}, "dim", ">= 1"),
        ({"mass": 0.0}, "mass", "> 0"),
        ({"mass": -1.0}, "mass", "> 0"),
        ({"input_gain": 0.0}, "input_gain", "> 0"),
        ({"damping": -0.1}, "damping", ">= 0"),
        ({"repulsion": -1.0}, "repulsion", ">= 0"),
        ({"attraction": -1.0}, "attraction", ">= 0"),
        ({"center_weights": -1.0}, "center_weights", ">= 0"),
        ({"energy_weights": [1, 1, 1, 1, 1, -1]}, "energy_weights", ">= 0"),
        ({"potential_weights": -0.5}, "potential_weights", ">= 0"),
        ({"mass": [1.0, 2.0]}, "mass", "length num_members=6"),
        ({"center_weights": 0.0}, "center_weights", "positive sum"),
        ({"mass": np.nan}, "mass", "finite"),
        ({"damping": np.inf}, "damping", "finite"),
        ({"repulsion": np.nan}, "repulsion", "finite"),
        ({"attraction": np.inf}, "attraction", "finite"),
    ],
)
def test_invalid_params_raise_naming_field(kwargs, field, allowed):
    with pytest.raises(ValueError) as err:
        SwarmParams(**kwargs)
    assert field in str(err.value) and allowed in str(err.value)


@pytest.mark.parametrize("name", [f.name for f in dataclasses.fields(ControllerGains)])
def test_gains_must_be_positive(name):
    with pytest.raises(ValueError, match=f"{name} must be a finite number > 0"):
        ControllerGains(**{name: 0.0})
