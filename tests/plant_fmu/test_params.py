"""The plants' parameter sets (plant_fmu/params.py) are their model.toml tables."""

import dataclasses
import math
import tomllib

import numpy as np
import pytest
from stewart_samples import P

from plant_fmu.params import StewartParams
from plant_fmu.variables import PACKAGE_DIR


def _toml_parameters():
    with open(PACKAGE_DIR / "stewart" / "model.toml", "rb") as fh:
        return {e["name"]: e for e in tomllib.load(fh)["parameter"]}


def test_params_fields_are_the_toml_parameters_with_their_defaults():
    table = _toml_parameters()
    assert [f.name for f in dataclasses.fields(StewartParams)] == list(table)
    for name, entry in table.items():
        value = getattr(P, name)
        start = entry["start"]
        if isinstance(start, list):
            assert isinstance(value, tuple) and value == tuple(float(v) for v in start)
        else:
            assert value == start


def test_params_overrides_and_errors():
    q = StewartParams.defaults(payload_mass=50.0, pose_start=np.zeros(6))
    assert q.m_total == pytest.approx(P.m + 50.0)
    assert q.pose_start == (0.0,) * 6
    with pytest.raises(ValueError, match="no_such_param"):
        StewartParams.defaults(no_such_param=1.0)
    with pytest.raises(ValueError, match="friction_model"):
        StewartParams.defaults(friction_model=7)
    with pytest.raises(ValueError, match="c_slope"):
        StewartParams.defaults(c_slope=(1.0, 2.0))
    with pytest.raises(ValueError, match="bogus"):
        P.replace(bogus=1)
    assert P.replace(flow_model=2).flow_model == 2
    assert P.theta_b_rad == pytest.approx(math.radians(P.theta_b))
    assert P.theta_t_rad == pytest.approx(math.radians(P.theta_t))
    assert P.c == pytest.approx(P.l_max - P.l_min)
    with pytest.raises(dataclasses.FrozenInstanceError):
        P.m = 1.0  # type: ignore[misc]
