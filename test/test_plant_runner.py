"""The plant node's ROS-free runner (wip_sim_node.runner): the lockstep sequence, the hold and
zeroing policies, the realtime pacing and the end of the run, without DDS."""
import dataclasses
import math
import threading

from wip_ros import ros_params
from wip_core.control.pid import DiscretePID
from wip_core.harness.loop import closed_loop
from wip_sim_node.runner import PlantRunner

from conftest import CONFIG


class Out:
    """Records what the node would publish."""

    def __init__(self):
        self.readings, self.states, self.ticks, self.warnings = [], [], [], []
        self.efforts = []
        self.ended = 0

    def reading(self, r, stamp_s, effort):
        self.readings.append((stamp_s, r))
        self.efforts.append(effort)

    def true_state(self, s, stamp_s):
        self.states.append(s)

    def clock_tick(self, t_s):
        self.ticks.append(t_s)

    def end(self):
        self.ended += 1

    def warn(self, message):
        self.warnings.append(message)


def params(*over):
    return ros_params.load(CONFIG, ["ros.mode=lockstep", *over])


def test_lockstep_is_the_headless_loop_bit_for_bit():
    p = params("ros.duration=30")
    out = Out()
    runner = PlantRunner(p, "lockstep", out)
    pid = DiscretePID.from_params(p)
    runner.lockstep_start()
    while not runner.over:
        s = out.states[-1]
        runner.command(pid.update(s.alpha, s.alpha_dot))
    ref = closed_loop(p, 30.0).rows
    got = [(s.t, s.A, s.alpha, s.alpha_dot, s.beta, s.beta_dot) for s in out.states]
    assert got == [r[:6] for r in ref] and len(got) == 301
    assert out.ended == 1 and not runner.fallen and runner.stats()["periods"] == 300
    assert len(out.ticks) == 301 and len(out.readings) == 301   # one synchronous reading each


def test_lockstep_timeout_holds_the_last_command_then_zeroes_it():
    p = params("ros.duration=100", "ros.torque_zero_after=0.05")   # ~0.22 time units
    out = Out()
    runner = PlantRunner(p, "lockstep", out)
    runner.lockstep_start()
    runner.command(0.01)                  # period 0 answered
    assert runner.plant.u == 0.01
    assert runner.timeout()               # period 1: held
    assert runner.plant.u == 0.01 and runner.zeroed == 0
    assert runner.timeout() and runner.timeout()   # 0.05 s of plant time passed: zeroed
    assert runner.plant.u == 0.0 and runner.zeroed >= 1 and runner.timeouts == 3
    assert any("holding the last one" in w for w in out.warnings)
    runner.waiting = False                # paused: a timeout does nothing
    assert not runner.timeout()


def test_a_fall_ends_the_run_with_where_it_fell():
    p = params("ros.duration=1000")
    out = Out()
    runner = PlantRunner(p, "lockstep", out)
    runner.lockstep_start()
    while not runner.over:
        runner.command(0.0)               # no control
    assert runner.fallen and out.ended == 1
    assert abs(runner.fall_at["alpha"]) > p["fall_limit"] and runner.fall_at["t"] < 1000


class FakeClock:
    """Wall time that moves only when the loop sleeps or spins."""

    def __init__(self):
        self.t = 100.0

    def __call__(self):
        self.t += 1e-5
        return self.t

    def sleep(self, d):
        self.t += d

    def wall_ns(self):
        return int(self.t * 1e9)


def controlled(p, clock, out, until=math.inf):
    """A runner whose true states are answered at once by the PID, up to t = until."""
    runner = PlantRunner(p, "realtime", out, clock=clock, wall_ns=clock.wall_ns,
                         sleep=clock.sleep)
    pid = DiscretePID.from_params(p)

    def answer(s, stamp_s, _record=out.true_state):
        _record(s, stamp_s)
        if s.t < until:
            runner.command(pid.update(s.alpha, s.alpha_dot))

    out.true_state = answer
    return runner


def test_realtime_paces_samples_counts_misses_and_zeroes_without_commands():
    p = ros_params.load(CONFIG, ["ros.mode=realtime", "ros.duration=5",
                                 "ros.torque_zero_after=0.1"])
    clock, out = FakeClock(), Out()
    runner = controlled(p, clock, out, until=4.05)   # periods 0..40 answered
    assert runner.n_sub == 23                      # 1 kHz rounded per 22.58 ms period
    runner.realtime_loop(threading.Event())
    st = runner.stats()
    assert out.ended == 1 and st["periods"] == 50 and not runner.fallen
    assert len(out.states) == 51 and st["samples"] == 50 * 23 + 1
    assert st["deadline_misses"] == 9              # periods from t = 4.1 ... 4.9: none
    assert st["zeroed"] == 1 and any("zero torque" in w for w in out.warnings)
    assert runner.plant.u == 0.0
    stamps = [t for t, _ in out.readings]
    assert all(isinstance(t, int) for t in stamps)          # whole ns (the wall clock)
    steps = [(b - a) * 1e-9 for a, b in zip(stamps, stamps[1:])]
    assert all(math.isclose(d, runner.sample_s, rel_tol=1e-6) for d in steps)


def test_each_sample_reports_the_torque_held_over_the_step_that_ends_at_it():
    """The wheel's effort in realtime: the torque of the step before the sample (the observer's
    forecast to its stamp holds it), zero before the first command, NaN over samples not
    published that held different torques; none in lockstep."""
    p = ros_params.load(CONFIG, ["ros.mode=realtime", "ros.duration=3"])
    clock, out = FakeClock(), Out()
    runner = controlled(p, clock, out)
    held = []
    step = runner.advance

    def advance(u, t_end):
        held.append(u)
        return step(u, t_end)

    runner.advance = advance
    runner.realtime_loop(threading.Event())
    assert out.efforts[0] == 0.0 and len(out.efforts) == len(held) + 1
    assert out.efforts[1:] == held and len(set(held)) > 10
    p = params("ros.duration=3")
    out = Out()
    runner = PlantRunner(p, "lockstep", out)
    runner.lockstep_start()
    while not runner.over:
        runner.command(0.01 * len(out.efforts))
    assert len(out.efforts) == 31 and all(math.isnan(e) for e in out.efforts)
    runner = PlantRunner(ros_params.load(CONFIG, ["ros.mode=realtime"]), "realtime", Out())
    runner.advance(0.1, 0.0)
    runner.advance(0.2, 0.0)                 # no sample between: the torque changed
    runner._reading(None, 0.0)
    runner.advance(0.2, 0.0)
    assert math.isnan(runner.out.efforts[0])
    runner._reading(None, 0.0)
    assert runner.out.efforts[1] == 0.2


def test_an_answer_that_comes_while_the_markers_go_out_is_not_a_miss():
    """The PID's answer to a period's first sample can come before the plant has drawn the
    markers of that sample (10 Hz, slower than the loop): it answers the period it starts,
    so a run answered at every period has no deadline miss, wherever the answer lands."""
    p = ros_params.load(CONFIG, ["ros.mode=realtime", "ros.duration=5"])
    clock, out = FakeClock(), Out()
    runner = PlantRunner(p, "realtime", out, clock=clock, wall_ns=clock.wall_ns,
                         sleep=clock.sleep)
    pid = DiscretePID.from_params(p)
    due = []

    def true_state(s, stamp_s, _record=out.true_state):
        _record(s, stamp_s)
        u = pid.update(s.alpha, s.alpha_dot)
        if len(out.states) % 4 == 0:
            runner.command(u)        # while the markers of this sample are drawn
        else:
            due.append(u)            # after them, with the next sample

    def reading(r, stamp_s, effort, _record=out.reading):
        _record(r, stamp_s, effort)
        while due:
            runner.command(due.pop())

    out.true_state, out.reading = true_state, reading
    runner.realtime_loop(threading.Event())
    assert runner.stats()["periods"] == 50 and not runner.fallen
    assert runner.stats()["deadline_misses"] == 0


def test_a_realtime_fall_between_periods_is_in_the_trace(tmp_path):
    trace = tmp_path / "trace.csv"
    p = ros_params.load(CONFIG, ["ros.mode=realtime", "ros.duration=1000",
                                 f"ros.trace_csv={trace}"])
    clock, out = FakeClock(), Out()
    runner = controlled(p, clock, out, until=-1.0)    # never answered: it falls
    runner.realtime_loop(threading.Event())
    runner.close()
    assert runner.fallen and out.ended == 1
    rows = [[float(x) for x in line.split(",")] for line in trace.read_text().splitlines()[1:]]
    periods = [r for r in rows if abs(r[0] / p["dt"] - round(r[0] / p["dt"])) < 1e-9]
    assert len(rows) == len(periods) + 1          # the fall fell between two periods' rows
    assert max(abs(r[2]) for r in periods) <= p["fall_limit"] < abs(rows[-1][2])
    assert rows[-1][0] == runner.fall_at["t"] and rows[-1][2] == runner.fall_at["alpha"]


def test_realtime_pause_resumes_from_its_sample_with_stamps_from_now():
    p = ros_params.load(CONFIG, ["ros.mode=realtime", "ros.duration=5"])
    clock, out = FakeClock(), Out()
    runner = controlled(p, clock, out)
    stop = threading.Event()
    out.reading = lambda r, st, e, _f=out.reading: (_f(r, st, e), len(out.readings) == 100
                                                    and stop.set())
    runner.realtime_loop(stop)
    assert not runner.over and len(out.readings) == 100
    clock.t += 10.0                                # paused for 10 s
    stop.clear()
    runner.realtime_loop(stop)
    stamps = [t for t, _ in out.readings]
    assert stamps[100] - stamps[99] > 9.9e9       # the pause, then steps again
    assert runner.over and runner.stats()["periods"] == 50 and len(out.readings) == 50 * 23 + 1


def test_the_run_waits_for_every_peer_and_says_which_is_missing():
    """status.waiting_for, the plant's start-up rule, on graph counts alone."""
    from wip_sim_node.status import Peers, waiting_for
    ready = Peers(true_state=0, sensors=1, clock=1, controller=True, command_publishers=1,
                  command_subscribers=1, estimate_publishers=1, estimate_subscribers=1)
    assert waiting_for(ready, recorders=0, exact=False) is None
    assert "sensor" in waiting_for(dataclasses.replace(ready, sensors=0), 0, False)
    assert "true_state" in waiting_for(ready, 0, exact=True)         # exact: the true state
    assert waiting_for(dataclasses.replace(ready, true_state=1, sensors=0), 0, True) is None
    assert "PID" in waiting_for(dataclasses.replace(ready, command_publishers=0), 0, False)
    assert "ros.controller" in waiting_for(dataclasses.replace(ready, controller=False), 0,
                                           False)
    assert "estimate" in waiting_for(dataclasses.replace(ready, estimate_subscribers=0), 0,
                                     False)
    # One recorder: every topic needs one more reader, markers and /clock included.
    one = dataclasses.replace(ready, true_state=1, sensors=2, clock=2, markers=(1, 1),
                              command_subscribers=2, estimate_subscribers=2)
    assert waiting_for(one, 1, False) is None
    assert "clock" in waiting_for(dataclasses.replace(one, clock=1), 1, False)
    assert "markers" in waiting_for(dataclasses.replace(one, markers=(1, 0)), 1, False)
    assert "recorder" in waiting_for(dataclasses.replace(one, command_subscribers=1), 1, False)


def test_the_run_clock_leaves_out_the_pauses():
    from wip_sim_node.status import RunClock
    now = [10.0]
    rc = RunClock(clock=lambda: now[0])
    assert rc.wall_s() == 0.0 and not rc.running
    rc.start()
    now[0] = 12.0
    rc.pause()
    now[0] = 15.0
    rc.resume()
    now[0] = 16.0
    rc.finish()
    now[0] = 99.0
    r = rc.rates(samples=600, periods=60)
    assert r["wall_s"] == 6.0 and r["paused_s"] == 3.0 and not rc.running
    assert r["sensor_rate_hz"] == 100.0 and r["periods_per_s"] == 10.0 and r["started"]


def test_the_loop_status_ranks_a_fall_misses_and_the_commander():
    from wip_ros.wire import ERROR, OK, WARN
    from wip_sim_node.status import loop_status
    st = {"fallen": False, "fall": None, "deadline_misses": 0, "timeouts": 0, "zeroed": 0,
          "periods": 5}
    assert loop_status(None, (OK, ""), "unconfigured", False) == (
        OK, "unconfigured (lifecycle): not configured")
    assert loop_status(st, (OK, ""), "active", False) == (OK, "5 periods, 0 misses, 0 timeouts")
    level, msg = loop_status({**st, "timeouts": 2}, (WARN, "another commander"), "active", False)
    assert level == WARN and msg.endswith("; another commander")
    level, msg = loop_status(st, (ERROR, "another commander"), "active", False)
    assert (level, msg) == (ERROR, "another commander")
    fall = {"alpha": 1.3, "fall_limit": 1.2, "t": 4.0}
    level, msg = loop_status({**st, "fallen": True, "fall": fall}, (OK, ""), "inactive", True)
    assert level == ERROR and msg.startswith("fallen: |alpha| = 1.3") and "lifecycle" not in msg


def test_the_startup_wait_gives_up_only_after_its_timeout_and_names_what_is_missing():
    from wip_sim_node.status import StartupWait
    now = [100.0]
    wait = StartupWait(5.0, clock=lambda: now[0])
    now[0] = 104.0
    assert wait.check("the PID's estimate subscription") is None     # still within 5 s
    now[0] = 105.5
    assert wait.check(None) is None                                  # ready: no error
    error = wait.check("the PID's estimate subscription")
    assert "after 5.0 s" in error and "the PID's estimate subscription" in error


def test_a_command_beyond_the_torque_limit_is_rejected_and_none_without_a_limit():
    import pytest
    from wip_ros.wire import Rejected, Units
    from wip_sim_node.status import command_torque
    units = Units.from_params(params())
    u = units.torque_from_si(0.5)
    assert command_torque(0.5, units, 0.0) == u                      # 0: no limit
    assert command_torque(0.5, units, abs(u)) == u                   # at the limit: taken
    with pytest.raises(Rejected) as e:
        command_torque(0.5, units, abs(u) * 0.99)
    assert e.value.kind == "out_of_range" and "torque_limit" in e.value.detail


def test_the_plant_diagnostics_carry_the_counts_the_commander_and_the_lifecycle_state():
    from wip_ros.wire import OK, WARN
    from wip_sim_node.status import RunClock, diagnostics, run_stats

    class Rejects:
        total, counts = 2, {"out_of_range": 2}

    p = params("ros.duration=1")
    runner = PlantRunner(p, "lockstep", Out())
    st = run_stats(runner, RunClock(), "lockstep", Rejects())
    assert st["rejected"] == 2 and st["rejected_by_kind"] == {"out_of_range": 2}
    assert st["mode"] == "lockstep" and st["periods"] == 0 and not st["started"]
    level, msg, values = diagnostics(st, True, (WARN, "another commander", {"others": 1}),
                                     "active", False)
    assert level == WARN and msg == "another commander"
    assert values["others"] == 1 and values["lifecycle_state"] == "active"
    assert None not in values.values() and "fall" not in values     # None is left out
    never = run_stats(None, RunClock(), "realtime", Rejects())
    assert diagnostics(never, False, (OK, "", {}), "unconfigured", False)[:2] == (
        OK, "unconfigured (lifecycle): not configured")


class Timer:
    """A node's timer as the pacing uses it: the executor runs callback while it runs."""

    def __init__(self, period_s, callback):
        self.period_s, self.callback, self.running = period_s, callback, True

    def cancel(self):
        self.running = False

    def reset(self):
        self.running = True


class Node:
    done = False

    def __init__(self):
        self.destroyed = []

    def create_timer(self, period_s, callback, clock=None):
        return Timer(period_s, callback)

    def destroy_timer(self, t):
        self.destroyed.append(t)


def test_realtime_pacing_hands_the_end_of_the_run_to_the_executor_s_thread():
    from wip_sim_node.pacing import pacing
    node, ended = Node(), []
    pace = pacing("realtime", PlantRunner(params("ros.duration=1"), "realtime", Out()), 0.5,
                  node, None)
    handover = pace._handover
    assert not handover.running
    pace.end(lambda: ended.append(threading.current_thread()))   # from the loop thread
    assert handover.running and ended == []
    handover.callback()                                           # the executor's thread
    assert ended == [threading.current_thread()] and not handover.running
    pace.destroy()
    assert node.destroyed == [handover]


def test_lockstep_pacing_waits_for_each_command_on_the_nodes_timer():
    from wip_sim_node.pacing import pacing

    p = params("ros.duration=1", "ros.torque_zero_after=10.0")
    out, node = Out(), Node()
    runner = PlantRunner(p, "lockstep", out)
    pace = pacing("lockstep", runner, 0.5, node, None)
    assert pace.timer.period_s == 0.5 and not pace.timer.running    # not before the start
    pace.start()
    assert pace.timer.running and runner.waiting and len(out.states) == 1
    pace.timer.callback()                                           # no command in time
    assert runner.timeouts == 1 and len(out.states) == 2
    pace.pause()
    assert not pace.timer.running and not runner.waiting
    node.done = True
    pace.resume()
    pace.timer.callback()                                           # ended: not a timeout
    assert runner.timeouts == 1
    pace.destroy()
    assert node.destroyed == [pace.timer]
