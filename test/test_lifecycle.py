"""Managed nodes, the one commander and honest diagnostics, over real DDS, as a user meets them:
a foreign lifecycle client (what `ros2 lifecycle get/set` does), a teleop left publishing
commands, an observer fed by half a robot."""
import json
import signal
import subprocess
import sys
import time

from ros_util import CONFIG, needs_netns, probe, procs, ros_env, spin_until  # noqa: F401

PY = sys.executable
NODES = ("/wip_plant", "/wip_observer", "/wip_pid")
DURATION = 80              # time units of the paused run: 18 s of wall time


def start_bringup(procs, env, tmp_path, *args):  # noqa: F811
    js = tmp_path / "summary.json"
    argv = [PY, "-m", "wip_bringup.bringup", "--config", CONFIG, "--quiet", "--json", str(js),
            "--mode", "realtime", *args]
    return procs.start(argv, env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT), js


def finish(pr, js, ex, timeout):
    end = time.monotonic() + timeout
    while pr.poll() is None:
        assert time.monotonic() < end, "wip-bringup did not end"
        ex.spin_once(timeout_sec=0.05)
    out = pr.communicate(timeout=30)[0]
    return pr.returncode, json.loads(js.read_text()), out


class Lifecycle:
    """GetState / ChangeState clients of the three nodes."""

    def __init__(self, node, ex):
        from lifecycle_msgs.srv import ChangeState, GetState
        self.ex = ex
        self.get = {n: node.create_client(GetState, f"{n}/get_state") for n in NODES}
        self.change = {n: node.create_client(ChangeState, f"{n}/change_state") for n in NODES}

    def call(self, client, req):
        fut = client.call_async(req)
        spin_until(self.ex, fut.done, 10, f"{client.srv_name}")
        return fut.result()

    def state(self, name):
        from lifecycle_msgs.srv import GetState
        if not self.get[name].service_is_ready():
            return "unreachable"
        return self.call(self.get[name], GetState.Request()).current_state.label

    def set(self, name, label):
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        req = ChangeState.Request(transition=Transition(label=label))
        return self.call(self.change[name], req).success


def diagnostics(node, name):
    from diagnostic_msgs.msg import DiagnosticArray
    seen = []
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda m: seen.extend((time.monotonic(), s) for s in m.status
                                                   if s.name == name), 50)
    return seen


@needs_netns
def test_a_foreign_lifecycle_client_pauses_the_pid_and_the_loop_recovers(procs, probe, tmp_path):  # noqa: F811,E501
    env = ros_env()
    node, ex = probe(env, "operator")
    lc = Lifecycle(node, ex)
    # Paused near t = 31, then 45 time units (10 s) for the loop to show it recovered.
    pr, js = start_bringup(procs, env, tmp_path, "--duration", str(DURATION),
                           "--set", "ros.torque_zero_after=0.3")
    spin_until(ex, lambda: all(lc.state(n) == "active" for n in NODES), 90,
               "all three nodes active")
    time.sleep(7.0)          # t ~ 31: the start's swing has settled (|alpha| < 1e-4 by t = 20)
    assert lc.set("/wip_pid", "deactivate")
    assert lc.state("/wip_pid") == "inactive"
    t_off = time.monotonic()
    # Longer than ros.torque_zero_after: the plant holds, then zeroes the torque.
    spin_until(ex, lambda: time.monotonic() - t_off > 0.6, 5, "the pause")
    assert lc.set("/wip_pid", "activate")
    assert lc.state("/wip_pid") == "active"
    code, s, out = finish(pr, js, ex, 120)
    assert code == 0, out
    pl, pid = s["plant"], s["pid"]
    assert not pl["fallen"] and pl["t"] >= DURATION - 1e-9, out
    assert pl["zeroed"] >= 1, pl                  # what a dead controller gets
    assert pid["activations"] == 2 and pid["commands"] > 500, pid
    # The end of the run is not a fault: the manager deactivates the PID as the plant ends.
    assert pid["watchdog_trips"] == 0, pid
    assert pid["lifecycle_state"] == "inactive" and pl["lifecycle_state"] == "inactive"
    assert s["observer"]["lifecycle_state"] == "inactive"
    assert "watchdog trips=0" in out


@needs_netns
def test_a_teleop_left_publishing_commands_is_refused_and_reported(procs, probe, tmp_path):  # noqa: F811,E501
    from std_msgs.msg import Float64MultiArray
    env = ros_env()
    node, ex = probe(env, "teleop")
    lc = Lifecycle(node, ex)
    plant_diag = diagnostics(node, "wip_plant: loop")
    # 8 s of the teleop, its status clears within a second or two, then Ctrl-C (at most 20 s).
    pr, js = start_bringup(procs, env, tmp_path, "--duration", "90",
                           "--set", "ros.diagnostics_period=0.2")
    spin_until(ex, lambda: lc.state("/wip_plant") == "active", 90, "the plant active")
    time.sleep(1.0)
    pub = node.create_publisher(Float64MultiArray, "/wip/effort_controller/commands", 10)
    t0 = time.monotonic()
    sent = 0
    while time.monotonic() - t0 < 7.0:            # [0.3] at 100 Hz toppled it within 7 s
        pub.publish(Float64MultiArray(data=[0.3]))
        sent += 1
        ex.spin_once(timeout_sec=0.01)
    errors = [st for t, st in plant_diag if t > t0 and st.level == b"\x02"]
    assert errors and "/teleop publishes commands" in errors[-1].message, \
        [st.message for _, st in plant_diag]
    node.destroy_publisher(pub)
    t1 = time.monotonic()
    spin_until(ex, lambda: any(t > t1 + 0.5 and st.level != b"\x02" for t, st in plant_diag),
               10, "the plant's status to clear once the teleop is gone")
    spin_until(ex, lambda: time.monotonic() > t1 + 3.0, 5, "the loop to run on")
    assert pr.poll() is None, "the run ended before the teleop's status cleared"
    pr.send_signal(signal.SIGINT)                 # Ctrl-C: a clean stop with a summary
    code, s, out = finish(pr, js, ex, 60)
    assert code == 0, out
    pl = s["plant"]
    assert not pl["fallen"], out
    refused = pl["command"].get("command.refused./teleop", 0)
    # Counted from the moment the monitor matched the teleop (discovery takes a while).
    assert 0.4 * sent < refused <= sent, (sent, pl["command"])
    # The teleop's commands did not get in (the PID's start-up zeros are not in its count).
    assert pl["commands"] < s["pid"]["commands"] + 50, (pl["commands"], s["pid"]["commands"])


@needs_netns
def test_an_observer_fed_half_a_robot_warns_then_errors(procs, probe):  # noqa: F811
    """Only the gyro/accelerometer topic arrives (no encoder): no estimate can be made."""
    from sensor_msgs.msg import JointState
    from wip_ros import convert
    env = ros_env()
    node, ex = probe(env)
    diag = diagnostics(node, "wip_observer: estimate")
    node.create_subscription(JointState, "/wip/estimate", lambda m: None, 10)
    from sensor_msgs.msg import Imu
    imu = node.create_publisher(Imu, "/wip/imu", 10)
    procs.start([PY, "-m", "wip_observer_node.observer_node", "--ros-args", "--params-file",
                 CONFIG, "-p", "observer.method:=inversion"], env,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    spin_until(ex, lambda: imu.get_subscription_count() >= 1, 60, "the observer to subscribe")
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.5:
        imu.publish(convert.imu_msg(time.time(), "imu_link", 0.0, (0.0, 9.8), 0.0, (0.0, 0.0)))
        ex.spin_once(timeout_sec=0.01)
    spin_until(ex, lambda: diag and time.monotonic() - diag[-1][0] < 0.5, 5, "a fresh status")
    # From the observer's first status on: on a slow machine it can warn before the probe
    # has seen its subscription (t0), since the wait for a valid estimate starts at activation.
    levels = [st.level for _t, st in diag]
    said = [(st.level, st.message) for _, st in diag]
    assert b"\x01" in levels[:-1] and levels[-1] == b"\x02", said
    last = diag[-1][1]
    assert "no valid estimate" in last.message or "no usable encoder" in last.message, last.message
