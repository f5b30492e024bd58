import pytest

from wip_core import params as P
from conftest import CONFIG


def test_parameter_file_equals_declared_defaults():
    assert set(P.load_yaml(CONFIG)) <= set(P.SPECS)
    assert P.load(CONFIG) == P.validate({})


@pytest.mark.parametrize("override, name", [
    ("dt=-0.1", "dt"),
    ("h=0.5", "h"),               # h > dt
    ("model=soft", "model"),
    ("k1=fast", "k1"),
    ("k1=true", "k1"),
    ("zeta=.nan", "zeta"),
    ("seed=1.5", "seed"),
    ("surface.kind=piecewise", "surface.values"),
    ("no_such_parameter=1", "no_such_parameter"),
])
def test_bad_values_name_the_parameter(override, name):
    with pytest.raises(P.ParameterError) as e:
        P.load(CONFIG, [override])
    assert e.value.name == name
    assert f"'{name}'" in str(e.value) and "allowed" in str(e.value)


def test_piecewise_surface_checks_lengths_and_order():
    ok = P.validate({"surface.kind": "piecewise", "surface.breaks": [1.0, 2.0],
                     "surface.values": [0.0, 0.1, -0.1]})
    assert ok["surface.values"] == [0.0, 0.1, -0.1]
    with pytest.raises(P.ParameterError):
        P.validate({"surface.kind": "piecewise", "surface.breaks": [2.0, 1.0],
                    "surface.values": [0.0, 0.1, -0.1]})


def test_hard_horizontal_refuses_an_inclined_surface():
    with pytest.raises(P.ParameterError) as e:
        P.validate({"model": "hard_horizontal", "surface.z0": 0.1})
    assert e.value.name == "surface.z0"
