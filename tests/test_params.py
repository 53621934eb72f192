import dataclasses

import pytest

from ncbf_gym import ACCParams, ConfigError, NCBFError


def test_defaults_are_the_papers_section_v_values():
    p = ACCParams()
    assert (p.M, p.g, p.r0, p.r1, p.r2) == (1650.0, 9.81, 0.1, 5.0, 0.25)
    assert (p.vf, p.z0, p.a0, p.vmax, p.vmin, p.vT) == (13.89, 100.0, 10.0, 55.0, 0.0, 24.0)
    assert (p.dt, p.p, p.cd, p.ca, p.chi3) == (0.1, 1.0, 0.4, 0.4, 10.0)
    assert (p.Delta, p.K, p.r, p.d) == (0.09, 0.2, 0.01, (0.1, 0.1))
    assert p.u_min == pytest.approx(-0.4 * 1650 * 9.81)
    assert p.u_max == pytest.approx(0.4 * 1650 * 9.81)


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        ACCParams().M = 1.0


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"M": 0.0}, "M"),
        ({"M": -1650.0}, "M"),
        ({"g": float("nan")}, "g"),
        ({"cd": 0.0}, "cd"),
        ({"ca": -0.1}, "ca"),
        ({"vmin": 10.0, "vmax": 5.0}, "vmax"),
        ({"vT": 60.0}, "vT"),
        ({"dt": 0.0}, "dt"),
        ({"Delta": -0.09}, "Delta"),
        ({"K": 0.0}, "K"),
        ({"r": 0.0}, "r"),
        ({"d": (0.0, 0.1)}, "d"),
        ({"d": (0.1,)}, "d"),
        ({"r1": -5.0}, "r1"),
        ({"a0": float("inf")}, "a0"),
        ({"M": "heavy"}, "M"),
        ({"K": True}, "K"),
    ],
)
def test_invalid_values_name_field_value_and_range(changes, field):
    with pytest.raises(ConfigError) as info:
        ACCParams(**changes)
    message = str(info.value)
    assert f"ACCParams.{field}=" in message
    assert "expected" in message
    assert isinstance(info.value, NCBFError) and isinstance(info.value, ValueError)


def test_from_dict_rejects_unknown_keys_and_lists_valid_ones():
    with pytest.raises(ConfigError, match=r"unknown ACCParams field\(s\) \['mass'\].*'M'"):
        ACCParams.from_dict({"mass": 1000.0})


def test_coerce_and_round_trip():
    p = ACCParams.coerce({"M": 1200, "d": [0.2, 0.3]})
    assert p.M == 1200.0 and isinstance(p.M, float) and p.d == (0.2, 0.3)
    assert ACCParams.from_dict(p.to_dict()) == p
    assert ACCParams.coerce(None) == ACCParams()
    assert p.replace(K=0.5).K == 0.5
    with pytest.raises(ConfigError, match="expected an ACCParams"):
        ACCParams.coerce(42)
