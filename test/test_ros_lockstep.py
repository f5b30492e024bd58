"""Lockstep over real DDS: three processes, the headless trajectory bit for bit."""
import pytest

from ros_util import (bringup, CONFIG, needs_netns, procs, read_trace,  # noqa: F401
                      ros_env)                                          # (procs: fixture)
from wip_ros import ros_params
from wip_core.harness import loop
from wip_ros import wire
from wip_core.estimation import make_observer
from wip_ros.scheduling import CHAIN_RANK

pytestmark = needs_netns


def headless_rows(p, duration, through_topics):
    """closed_loop's rows; through_topics: the readings as the SI topics carry them."""
    inner = make_observer(p)
    obs = inner
    if through_topics:
        units = wire.Units.from_params(p)

        class OverTopics:
            needs_truth = takes_command = sequential = False
            slip = None
            command = inner.command

            def update(self, r):
                return inner.update(wire.over_topics(r, units))
        obs = OverTopics()
    return [loop.format_row(r[:8]).split(",")
            for r in loop.closed_loop(p, duration, observer=obs).rows]


def test_lockstep_paper_run_equals_wip_simulate_to_the_last_bit(procs, tmp_path):  # noqa: F811
    """Paper parameters, exact observer (the file's default): the torques (and the whole state)
    of the node suite are wip-simulate's, compared as repr strings."""
    trace = tmp_path / "trace.csv"
    code, s, out = bringup(procs, ros_env(), ["--mode", "lockstep", "--duration", "60",
                                              "--seed", "3", "--trace", str(trace)], 90, tmp_path)
    assert code == 0, out
    assert s["plant"]["fallen"] is False and s["plant"]["periods"] == 600
    assert s["plant"]["timeouts"] == 0 and s["plant"]["rejected"] == 0
    assert s["pid"]["commands"] == 601 and s["pid"]["watchdog_trips"] == 0
    ros = read_trace(trace)
    ref = headless_rows(ros_params.load(CONFIG, ["seed=3"]), 60.0, through_topics=False)
    assert len(ros) == len(ref) == 601
    torques = [r[6] for r in ros]
    assert torques == [r[6] for r in ref]
    assert ros == ref
    assert max(abs(float(r[2])) for r in ros) < 0.05     # upright


@pytest.mark.parametrize("method", ["inversion", "ukf"])
def test_lockstep_sensor_observers_are_deterministic(procs, tmp_path, method):  # noqa: F811
    """An observer on the sensor topics: the loop equals closed_loop fed the readings the SI
    topics carry (wip_ros.wire.over_topics), bit for bit -- including the UKF, whose
    forecast needs the previous period's command before the next reading."""
    trace = tmp_path / "trace.csv"
    dur = 20.0
    code, s, out = bringup(procs, ros_env(), ["--mode", "lockstep", "--duration", str(dur),
                                              "--set", f"observer.method={method}",
                                              "--trace", str(trace)], 90, tmp_path)
    assert code == 0, out
    assert s["observer"]["updates"] == 201 and s["observer"]["rejected"] == 0
    ros = read_trace(trace)
    p = ros_params.load(CONFIG, [f"observer.method={method}"])
    assert ros == headless_rows(p, dur, through_topics=True)


def test_bringup_records_every_message_of_a_lockstep_run(procs, tmp_path):  # noqa: F811
    """--record DIR: wip-record subscribes first and the plant waits for it, so the bag holds
    every period's message, with the values the trace has."""
    from pathlib import Path

    from rosbags.highlevel import AnyReader
    trace, bag = tmp_path / "trace.csv", tmp_path / "bag"
    code, s, out = bringup(procs, ros_env(), ["--mode", "lockstep", "--duration", "10",
                                              "--record", str(bag), "--trace", str(trace)],
                           90, tmp_path)
    assert code == 0, out
    counts, alphas = {}, []
    with AnyReader([Path(bag)]) as reader:
        for conn, _, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/wip/true_state":
                m = reader.deserialize(raw, conn.msgtype)
                alphas.append(repr(float(m.position[list(m.name).index("alpha")])))
    for topic in ("/clock", "/wip/imu", "/wip/wheel/joint_states", "/wip/true_state",
                  "/wip/estimate", "/wip/effort_controller/commands"):
        assert counts.get(topic) == 101, (topic, counts)
    assert alphas == [r[2] for r in read_trace(trace)]


def test_slip_is_flagged_on_the_estimate_and_in_the_observer_diagnostics(
        procs, tmp_path):  # noqa: F811
    """Encoder slip injected on [5, 7): the UKF's detector flags one episode of about the
    20 slipping samples; the counters reach the node's summary (its diagnostics' keys)."""
    code, s, out = bringup(procs, ros_env(), [
        "--mode", "lockstep", "--duration", "20", "--set", "observer.method=ukf",
        "--set", "sensors.model=datasheet", "--set", "sensors.encoder.slip_ratio=0.5",
        "--set", "sensors.encoder.slip_intervals=[5.0,7.0]"], 90, tmp_path)
    assert code == 0, out
    obs = s["observer"]
    assert obs["slip_detect"] == "true" and obs["slip_episodes"] == "1"
    assert 18 <= int(obs["slip_alarms"]) <= 24 and obs["slip_flagged_now"] == 0
    assert s["plant"]["fallen"] is False


def test_pinned_fifo_lockstep_is_the_same_trajectory(procs, tmp_path):  # noqa: F811
    """ros.cpu and ros.realtime_priority change how fast the loop runs, not what it computes:
    every node reports the scheduling it got, and the trajectory is closed_loop's bit for bit."""
    trace = tmp_path / "trace.csv"
    dur = 10.0
    code, s, out = bringup(procs, ros_env(), ["--mode", "lockstep", "--duration", str(dur),
                                              "--set", "observer.method=inversion",
                                              "--set", "ros.cpu=0",
                                              "--set", "ros.realtime_priority=5",
                                              "--trace", str(trace)], 90, tmp_path)
    assert code == 0, out
    for role in ("plant", "observer", "pid"):
        got = s[role]["scheduling"]
        assert got["cpu"] == 0, (role, got)
        assert (got["realtime_priority"] == 5 + CHAIN_RANK[role]
                or "ros.realtime_priority" in got["refused"])
    p = ros_params.load(CONFIG, ["observer.method=inversion"])
    assert read_trace(trace) == headless_rows(p, dur, through_topics=True)


def test_lockstep_with_three_drivers_is_deterministic(procs, tmp_path):  # noqa: F811
    """sensors.timing = drivers (200 / 100 / 50 Hz, stamp offsets and jitter) in lockstep:
    the same seed gives the same trajectory, and it is the headless loop's to rounding: the
    stamps cross the topics as whole nanoseconds (about 1e-9 in the torque). Quantized
    (datasheet) sensors would turn that into whole counts and codes, so the paper's
    unquantized errors are used here."""
    over = ["observer.method=ukf", "sensors.accel_definition=body",
            "sensors.timing=drivers", "sensors.gyro.stamp_offset_s=0.0004",
            "sensors.accel.stamp_offset_s=0.0007", "sensors.encoder.stamp_offset_s=0.0011",
            "sensors.gyro.stamp_jitter_s=0.0001"]
    traces = []
    for run in range(2):
        trace = tmp_path / f"trace{run}.csv"
        args = ["--mode", "lockstep", "--duration", "20", "--trace", str(trace)]
        for o in over:
            args += ["--set", o]
        code, s, out = bringup(procs, ros_env(), args, 90, tmp_path)
        assert code == 0, out
        assert s["observer"]["updates"] == 201 and s["plant"]["timeouts"] == 0
        fu = s["observer"]["fusion"]
        assert fu["/wip/imu.measures"] == "gyro" and fu["/wip/accel.measures"] == "accel"
        assert fu["/wip/wheel/joint_states.late"] == 0
        traces.append(read_trace(trace))
    assert traces[0] == traces[1]
    ref = loop.closed_loop(ros_params.load(CONFIG, over), 20.0).rows
    assert len(ref) == len(traces[0]) == 201
    assert max(abs(float(r[2]) - x[2]) for r, x in zip(traces[0], ref)) < 1e-7
    assert max(abs(float(r[6]) - x[6]) for r, x in zip(traces[0], ref)) < 1e-7


def test_a_parameter_file_with_integer_literals_runs_the_loop(procs, tmp_path):  # noqa: F811
    """Hand-written YAML writes whole floats as integers (zeta: 10, duration: 20): every node
    takes them as the floats they are, and the run is the one of the file with 10.0, 20.0."""
    import re
    text = open(CONFIG, encoding="utf-8").read()
    for name, value in (("zeta", "10"), ("gamma", "1"), ("wheel_radius", "0.1"),
                        ("duration", "20"), ("command_timeout", "10"), ("startup_timeout", "30")):
        text, n = re.subn(rf"^(\s*{name}:)\s*[0-9.e+-]+", rf"\g<1> {value}", text, count=1,
                          flags=re.M)
        assert n == 1, name
    ints = tmp_path / "ints.yaml"
    ints.write_text(text.replace("mode: realtime", "mode: lockstep"), encoding="utf-8")
    trace = tmp_path / "trace.csv"
    code, s, out = bringup(procs, ros_env(), ["--config", str(ints), "--trace", str(trace)],
                           90, tmp_path)
    assert code == 0, out
    assert s["plant"]["periods"] == 200 and s["plant"]["timeouts"] == 0
    assert read_trace(trace) == headless_rows(ros_params.load(CONFIG), 20.0, through_topics=False)
