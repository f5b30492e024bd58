import pytest

from wip_core import params
from wip_ros import ros_params
from conftest import CONFIG


def test_parameter_file_equals_declared_defaults():
    assert set(params.load_yaml(CONFIG)) <= set(ros_params.SPECS)
    assert ros_params.load(CONFIG) == ros_params.validate({})
    assert params.load(CONFIG) == params.validate({}) == params.defaults()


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
    with pytest.raises(params.ParameterError) as e:
        params.load(CONFIG, [override])
    assert e.value.name == name
    assert f"'{name}'" in str(e.value) and "allowed" in str(e.value)


def test_piecewise_surface_checks_lengths_and_order():
    ok = params.validate({"surface.kind": "piecewise", "surface.breaks": [1.0, 2.0],
                          "surface.values": [0.0, 0.1, -0.1]})
    assert ok["surface.values"] == [0.0, 0.1, -0.1]
    with pytest.raises(params.ParameterError):
        params.validate({"surface.kind": "piecewise", "surface.breaks": [2.0, 1.0],
                         "surface.values": [0.0, 0.1, -0.1]})


def test_hard_horizontal_refuses_an_inclined_surface():
    with pytest.raises(params.ParameterError) as e:
        params.validate({"model": "hard_horizontal", "surface.z0": 0.1})
    assert e.value.name == "surface.z0"


def test_the_core_passes_over_the_ros_layers_names_and_the_ros_layer_checks_them():
    """Headless tools read config/wip.yaml and its ros: section without checking it; the ROS
    layer's table (wip_ros.ros_params) refuses a bad or misspelt ros.* value, naming it."""
    assert "ros.mode" not in params.SPECS and "ros.mode" in ros_params.SPECS
    assert "ros.mode" not in params.load(CONFIG, ["ros.mode=lockstep"])
    assert ros_params.load(CONFIG, ["ros.mode=lockstep"])["ros.mode"] == "lockstep"
    for bad, name in (("ros.mode=sometimes", "ros.mode"), ("ros.mdoe=lockstep", "ros.mdoe")):
        with pytest.raises(params.ParameterError) as e:
            ros_params.load(CONFIG, [bad])
        assert e.value.name == name
    with pytest.raises(params.ParameterError):
        params.load(CONFIG, ["sensros.model=ideal"])          # a core typo stays an error


def test_typed_groups_are_frozen_nested_and_carry_the_derived_quantities():
    import dataclasses
    p = params.load(CONFIG, ["dt=0.1", "h=0.03", "model=hard_inclined", "surface.breaks=[]"])
    cfg = params.typed(p)
    assert cfg.observer.ukf.accel_noise == p["observer.ukf.accel_noise"]
    assert cfg.sensors.gyro.rate_hz == p["sensors.gyro.rate_hz"] and cfg.k1 == p["k1"]
    assert cfg["observer.fusion.max_age"] == p["observer.fusion.max_age"]
    assert cfg.surface.breaks == ()                              # frozen all the way down
    assert cfg.T == params.time_unit_s(p["wheel_radius"], p["rho"], p["gamma"], p["g"])
    assert cfg.substeps == 4 == params.substeps(0.1, 0.03)
    assert cfg.hard is True and params.typed(params.defaults()).hard is False
    assert cfg.flat() == p
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.k1 = 2.0
    with pytest.raises(KeyError):
        cfg["observer.ukf"]                                      # a group, not a value


def test_a_config_is_typed_once_and_changed_only_through_checked_copies():
    import pickle
    p = params.load(CONFIG)
    cfg = params.config(p)
    assert params.config(cfg) is cfg                     # passed on as it is, not typed again
    assert cfg.get("observer.ukf.measure") == "raw" and cfg.get("ros.mode", "none") == "none"
    q = cfg.updated({"observer.method": "ukf", "k1": 2})
    assert q.observer.method == "ukf" and q.k1 == 2.0 and isinstance(q.k1, float)
    assert cfg.observer.method == p["observer.method"] and cfg.k1 == p["k1"]
    with pytest.raises(params.ParameterError) as e:
        cfg.updated({"sensors.model": "none"})
    assert e.value.name == "sensors.model"
    assert pickle.loads(pickle.dumps(q)).flat() == q.flat()    # a dask chunk carries one


def test_the_derived_quantities_are_computed_once_per_config(monkeypatch):
    """One Bridge (observer, fusion front end, schedule, units) computes T once."""
    from wip_observer_node.core_bridge import Bridge
    calls = []
    real = params.time_unit_s
    monkeypatch.setattr(params, "time_unit_s", lambda *a: calls.append(a) or real(*a))
    cfg = ros_params.typed(ros_params.load(CONFIG, ["observer.method=ukf"]))
    Bridge(cfg, {"imu": "wip/imu", "accel": "wip/accel", "paper_accel": "wip/paper_accel",
                 "wheel": "wip/wheel/joint_states"})
    assert len(calls) == 1


def test_the_code_reads_parameters_as_typed_groups_only():
    """No p["model"] beside cfg.model: outside the tables themselves, no parameter is read
    from a mapping by its dotted name, and the time unit is the Config's."""
    import ast
    import pathlib
    names = set(ros_params.SPECS)
    src = pathlib.Path(__file__).resolve().parents[1] / "src"
    found = []
    for f in sorted(src.rglob("*.py")):
        if f.name in ("params.py", "ros_params.py"):
            continue
        tree = ast.parse(f.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Constant) \
                    and node.slice.value in names \
                    and ast.unparse(node.value) in ("p", "cfg", "self.p", "self.cfg"):
                found.append(f"{f.name}:{node.lineno} {ast.unparse(node)}")
            if isinstance(node, ast.Attribute) and node.attr == "time_unit_s":
                found.append(f"{f.name}:{node.lineno} time_unit_s")
    assert found == []


def test_each_node_declares_only_the_groups_it_reads():
    """The groups partition the core table; the PID has no sensor model, the plant no filter
    tuning, every node its own ros.* knobs and no other node's."""
    assert sorted(n for g in params.GROUPS.values() for n in g) == sorted(params.SPECS)
    pid, plant, obs = (set(ros_params.node_names(r)) for r in ("pid", "plant", "observer"))
    assert {"k1", "dt", "model", "surface.z0", "initial.A", "ros.watchdog_timeout"} <= pid
    assert not any(n.startswith(("sensors.", "observer.", "slip.")) for n in pid)
    assert "ros.sensor_rate_hz" not in pid and "ros.watchdog_timeout" not in plant
    assert "observer.method" in plant and "observer.ukf.accel_noise" not in plant
    assert set(params.SPECS) <= obs and "ros.duration" not in obs
    values = ros_params.validate({})
    cfg = params.typed({n: values[n] for n in ros_params.node_names("pid")}, ros_params.SPECS)
    assert cfg.ros.watchdog_timeout == ros_params.ROS_SPECS["ros.watchdog_timeout"].default
    assert not hasattr(cfg, "sensors") and cfg.T > 0
