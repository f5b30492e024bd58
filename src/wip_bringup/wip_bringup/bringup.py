"""wip-bringup: the closed loop over DDS: plant, observer and PID as three processes.

Each node gets ``--ros-args --params-file CONFIG`` plus the mode, duration and overrides as
``-p name:=value``, and ros.autostart false: wip-bringup is their lifecycle manager. It
configures the three and activates the PID, the observer and the plant through the standard
lifecycle_msgs services, as any client may (`ros2 lifecycle set /wip_pid deactivate`). The run
ends when the plant ends it (duration reached, or a fall: the plant deactivates itself, and the
PID and the observer are deactivated at once, so their watchdogs do not count the end as a
fault), or on Ctrl-C / SIGTERM; then the nodes are stopped with SIGINT (SIGKILL after a grace
period) and a summary is printed. DDS stays on loopback: ROS_AUTOMATIC_DISCOVERY_RANGE is set
to LOCALHOST for every child, and ``--netns`` runs the whole loop in a private network
namespace (unshare), as the tests do.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time

from wip_core import params
from wip_ros import ros_params
from wip_core.harness.cli import EXIT_CODES, default_config, output_folder
from wip_ros import topics
from wip_ros import discovery, scheduling
from wip_ros.topics import SUMMARY_PREFIX

# The suite's topics in the default namespace, as the recorder subscribes to them.
SUITE_TOPICS = tuple(("/" + t.lstrip("/"), ty) for t, ty in topics.SUITE_TOPICS)
NODES = (("plant", "wip_sim_node.plant_node"), ("observer", "wip_observer_node.observer_node"),
         ("pid", "wip_pid_node.pid_node"))


# The PID's watchdog runs on sim time in lockstep (a wall-clock one could fire during a slow
# period and inject a command). The observer needs no clock but for its future-stamp check, and
# a /clock subscription costs each lockstep period a callback, so it stays on wall time.
SIM_TIME_ROLES = ("pid",)
# --foxglove: how long the server outlives the nodes at the end (two looks at the graph).
FOXGLOVE_LAST_LOOK_S = 1.2
# --foxglove: the robot drawn this often (markers cost only while subscribed).
FOXGLOVE_MARKERS_HZ = 10.0


GOAL_STATE = {"configure": "inactive", "activate": "active", "deactivate": "inactive",
              "cleanup": "unconfigured", "shutdown": "finalized"}


class Manager:
    """The lifecycle client of the three nodes (rclpy, in this process)."""

    def __init__(self, names: dict):
        import rclpy
        from lifecycle_msgs.msg import TransitionEvent
        from lifecycle_msgs.srv import ChangeState, GetState
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, args=[])
        self.node = rclpy.create_node("wip_bringup", context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.names = names
        self.change = {r: self.node.create_client(ChangeState, f"{n}/change_state")
                       for r, n in names.items()}
        self.get = {r: self.node.create_client(GetState, f"{n}/get_state")
                    for r, n in names.items()}
        self.ChangeState = ChangeState
        self.plant_ended = False
        self.node.create_subscription(TransitionEvent, f"{names['plant']}/transition_event",
                                      self._on_plant_transition, 10)

    def _on_plant_transition(self, ev) -> None:
        if ev.start_state.label == "active":       # deactivating (run over) or shutting down
            if not self.plant_ended:
                self.plant_ended = True
                for role in ("pid", "observer"):
                    self.transition(role, "deactivate", wait=False)

    def spin(self, seconds: float) -> None:
        self.executor.spin_once(timeout_sec=seconds)

    def wait_services(self, alive, timeout: float) -> str | None:
        """None once every node's lifecycle services are up, else what is missing."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            missing = [r for r in self.names
                       if not (self.change[r].service_is_ready()
                               and self.get[r].service_is_ready())]
            if not missing:
                return None
            dead = alive()
            if dead:
                return dead
            self.spin(0.05)
        return "no lifecycle services from " + ", ".join(self.names[r] for r in missing)

    def _call(self, client, req, seconds: float):
        return self._answer(client, client.call_async(req), seconds)

    def _answer(self, client, fut, seconds: float):
        end = time.monotonic() + seconds
        while not fut.done() and time.monotonic() < end:
            self.spin(0.05)
        if not fut.done():
            client.remove_pending_request(fut)
            return None
        return fut.result()

    def transition(self, role: str, label: str, wait: bool = True, timeout: float = 30.0,
                   heard=None, sent=None):
        """Ask role's node for a transition; with wait, True once it is in the goal state.

        Without wait, return the request's future; sent: that future, for a transition
        requested so already.

        Fast DDS drops a response whose reply reader the server has not matched yet, so a
        request left unanswered is followed by get_state, and sent again if the node is not
        in the goal state. The timeout measures silence: heard() is when the node last wrote
        a line (a node compiling its core on a cold cache says so every few seconds, and its
        executor answers nothing until it is done).
        """
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import GetState
        req = self.ChangeState.Request(transition=Transition(label=label))
        if not wait:
            return self.change[role].call_async(req)
        end = time.monotonic() + timeout
        send, res = True, None
        while time.monotonic() < max(end, (heard() + timeout) if heard else end):
            if send:
                res = (self._call(self.change[role], req, 5.0) if sent is None else
                       self._answer(self.change[role], sent, 5.0))
                sent = None
                if res is not None and res.success:
                    return True
                send = False
            state = self._call(self.get[role], GetState.Request(), 2.0)
            if state is None:       # busy in a callback (compiling): the request is queued
                continue
            label_now = state.current_state.label
            if label_now == GOAL_STATE[label]:
                return True
            if label_now.endswith("ing"):           # still in the transition: wait for it
                self.spin(0.1)
                continue
            if res is not None:                     # answered, refused, not in the goal state
                return False
            send = True                             # the request was lost: send it again
        return False

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def node_names(remaps: list) -> dict:
    """Return the nodes' fully qualified names, with a namespace given by --remap __ns:=/robot."""
    ns = ""
    for r in remaps:
        a, _, b = r.partition(":=")
        if a == "__ns":
            ns = "/" + b.strip("/") if b.strip("/") else ""
    return {role: f"{ns}/wip_{role}" for role, _ in NODES}


def ros_value(v) -> str:
    """Format a -p value in the ROS command-line (YAML) syntax."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(repr(float(x)) for x in v) + "]"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def node_argv(module: str, role: str, config: str | None, values: dict, remaps: list,
              mode: str, extra: dict) -> list:
    argv = [sys.executable, "-m", module, "--ros-args"]
    if config:
        argv += ["--params-file", config]
    for k, v in values.items():
        argv += ["-p", f"{k}:={ros_value(v)}"]
    for k, v in extra.items():
        argv += ["-p", f"{k}:={ros_value(v)}"]
    if mode == "lockstep" and role in SIM_TIME_ROLES:
        argv += ["-p", "use_sim_time:=true"]
    for r in remaps:
        argv += ["-r", r]
    return argv


def child_env() -> dict:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 200 + 1))
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    discovery.use_profile(env)
    return env


def reexec_in_netns(argv: list) -> None:
    """Run this command again inside a private network namespace with only loopback up."""
    if os.environ.get("WIP_IN_NETNS") == "1":
        return
    if not shutil.which("unshare"):
        sys.exit("wip-bringup: --netns needs 'unshare' (util-linux)")
    os.environ["WIP_IN_NETNS"] = "1"
    flag = "-n" if os.geteuid() == 0 else "-rn"
    cmd = ["unshare", flag, "sh", "-c", 'ip link set lo up && exec "$@"', "sh",
           sys.executable, "-m", "wip_bringup.bringup", *argv]
    os.execvp("unshare", cmd)


def recorder_argv(out: str, storage: str, remaps: list, mode: str, split=()) -> list:
    """wip-record (wip_tools) on every suite topic, remapped names included.

    split: further wip-record options (--max-bag-size, --max-bag-duration,
    --chunk-compression), passed on as given.
    """
    ren = {}
    for r in remaps:
        a, b = r.split(":=", 1)
        ren["/" + a.lstrip("/")] = "/" + b.lstrip("/")
    topics = [f"{ren.get(t, t)}:{ty}" for t, ty in SUITE_TOPICS]
    argv = [sys.executable, "-m", "wip_tools.record", "-o", out, "-s", storage,
            "--topics", *topics]
    return argv + (["--lockstep"] if mode == "lockstep" else []) + list(split)


def recording_line(rec: dict | None, code: int | None, bag: str, lockstep: bool,
                   T: float) -> str | None:
    """Return the summary's line on a failed recording (None if it did not fail)."""
    if not rec or "failed" not in rec:
        if code in (0, None):
            return None
        return (f"  recording: FAILED: wip-record exited with status {code}; see its log "
                f"above ({bag})")
    if rec.get("until_stamp_s") is not None and lockstep:
        until = (f"up to t = {rec['until_stamp_s'] / T:.6g} ({rec['until_stamp_s']:.3f} s "
                 f"simulated, {rec['until_topic']} stamp)")
    elif rec.get("until_receive_s"):
        until = "up to " + time.strftime("%Y-%m-%d %H:%M:%S UTC",
                                         time.gmtime(rec["until_receive_s"]))
    else:
        until = "nothing (no message kept)" if "messages" in rec else "an unknown time " \
            "(it could not be read back)"
    n = f", {rec['messages']} messages" if "messages" in rec else ""
    return (f"  recording: FAILED: {rec['bag']}: {rec['failed']}; the bag holds the run "
            f"{until}{n}; the loop went on without it")


class Child:
    """A node or the recorder: its stdout parsed (summary) and echoed, its stderr passed on."""

    def __init__(self, role: str, argv: list, env: dict, echo: bool):
        self.role = role
        self.summary = None
        self.ready = threading.Event()
        self.heard = time.monotonic()      # when it last wrote a line (its sign of life)
        self.proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, start_new_session=True)
        self.echo = echo
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()
        self.err_reader = threading.Thread(target=self._read_err, daemon=True)
        self.err_reader.start()

    def _read_err(self) -> None:
        for line in self.proc.stderr:
            self.heard = time.monotonic()
            sys.stderr.write(line)
            sys.stderr.flush()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.heard = time.monotonic()
            if line.startswith("wip-record: recording to"):
                self.ready.set()
            if line.startswith(SUMMARY_PREFIX):
                try:
                    self.summary = json.loads(line[len(SUMMARY_PREFIX):])
                except json.JSONDecodeError:
                    pass
            elif self.echo:
                sys.stdout.write(f"[{self.role}] {line}")

    def interrupt(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)

    def stop(self, grace: float) -> None:
        self.interrupt()
        try:
            self.proc.wait(grace)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
        self.reader.join(2)
        self.err_reader.join(2)


def bring_up(manager: Manager, children: list, stop: threading.Event, timeout: float
             ) -> str | None:
    """Configure the three nodes, then activate the PID, the observer and the plant.

    Return None, or why the loop could not be brought up.
    """
    def dead():
        gone = [f"{c.role} exited ({c.proc.returncode})" for c in children
                if c.proc.poll() is not None]
        return ", ".join(gone) if gone else ("interrupted" if stop.is_set() else None)

    why = manager.wait_services(dead, timeout)
    if why:
        return why
    child = {c.role: c for c in children}
    for label, order in (("configure", ("plant", "observer", "pid")),
                         ("activate", ("pid", "observer", "plant"))):
        # The nodes load their compiled core while configuring: all at once. Each activation
        # waits for the one before, since a node subscribes once its readers are matched.
        sent = ({role: manager.transition(role, label, wait=False) for role in order}
                if label == "configure" else {})
        for role in order:
            if not manager.transition(role, label, timeout=timeout,
                                      heard=lambda c=child[role]: c.heard, sent=sent.get(role)):
                gone = dead()
                return (f"{manager.names[role]}: {label} failed"
                        + (f" ({gone})" if gone else " (see its log)"))
    return None


def format_summary(cfg: params.Config, s: dict, wall: float) -> str:
    pl, ob, pid = s.get("plant") or {}, s.get("observer") or {}, s.get("pid") or {}
    T = params.config(cfg).T
    lines = []
    if pl and "periods" not in pl:
        lines.append(f"wip-bringup: mode={pl['mode']}: the plant was never configured")
    elif pl:
        lines.append(f"wip-bringup: mode={pl['mode']} periods={pl['periods']} "
                     f"t={pl['t']:g} ({pl['t'] * T:.3f} s simulated) in {pl['wall_s']:.2f} s wall "
                     f"({pl['periods_per_s']:.1f} periods/s)")
        lines.append(f"  plant: deadline misses={pl['deadline_misses']} "
                     f"command timeouts={pl['timeouts']} torque zeroed={pl['zeroed']} "
                     f"sensor samples={pl['samples']} ({pl['sensor_rate_hz']:.1f} Hz) "
                     f"skipped={pl['skipped_samples']} rejected commands={pl['rejected']}")
        f = pl["final"]
        lines.append(f"  final: A={f['A']:.6g} alpha={f['alpha']:.6g} alpha'={f['alpha_dot']:.6g} "
                     f"beta={f['beta']:.6g} beta'={f['beta_dot']:.6g} contact={f['contact']}")
        fa = pl.get("fall")
        lines.append("  fallen: " + (f"YES: |alpha| = {abs(fa['alpha']):.4g} rad > fall_limit "
                                     f"{fa['fall_limit']:g} at t = {fa['t']:g} "
                                     f"({fa['t'] * T:.3f} s); run ended" if fa else
                                     "YES" if pl["fallen"] else "no"))
    else:
        lines.append("wip-bringup: the plant gave no summary (it did not start or was killed)")
    if ob:
        lines.append(f"  observer: {ob['method']}: updates={ob['updates']} rejected readings="
                     f"{ob['rejected']} {ob['rejected_by_kind'] or ''} invalid estimates="
                     f"{ob['invalid_estimates']} instants without an estimate="
                     f"{ob.get('instants_without_estimate', 0)}")
        if ob.get("dropped"):
            lines.append("  injected loss: dropped "
                         + " ".join(f"{k}={v}" for k, v in ob["dropped"].items()))
        fu = ob.get("fusion") or {}
        for topic in sorted({k.rsplit(".", 1)[0] for k in fu if k.endswith(".received")}):
            lines.append(f"  {topic}: measures {fu[topic + '.measures']}: received="
                         f"{fu[topic + '.received']} used={fu[topic + '.used']} "
                         f"late={fu[topic + '.late']} out of order={fu[topic + '.out_of_order']} "
                         f"restarts={fu[topic + '.restarts']} refused={fu[topic + '.rejected']}")
        if "status" in ob:
            lines.append(f"  observer status: {('OK', 'WARN', 'ERROR')[ob['level']]}: "
                         f"{ob['status']}")
    if pid:
        lat = (f" sensor->command latency p50={pid['latency_p50_ms']:.3f} ms "
               f"p99={pid['latency_p99_ms']:.3f} ms" if "latency_p50_ms" in pid else "")
        lines.append(f"  pid: commands={pid['commands']} watchdog trips={pid['watchdog_trips']} "
                     f"invalid estimates held={pid['invalid_estimates']} "
                     f"rejected={pid['rejected']}{lat}")
    lines.append(f"  total wall time {wall:.2f} s")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="wip-bringup", description=__doc__, epilog=EXIT_CODES,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=None, help="parameter file (default ./config/wip.yaml)")
    ap.add_argument("--mode", choices=("realtime", "lockstep"), default=None,
                    help="default: ros.mode of the parameter file")
    ap.add_argument("--duration", type=float, default=None,
                    help="model time to run (units of sqrt(l/g), as wip-simulate --duration); "
                         "0 = until Ctrl-C; default: ros.duration of the parameter file")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="override a parameter for all nodes (repeatable)")
    ap.add_argument("--seed", type=int, default=None, help="sensor-noise seed")
    ap.add_argument("--trace", default=None, metavar="CSV",
                    help="plant writes one row per control period (t..contact) to CSV")
    ap.add_argument("--remap", action="append", default=[], metavar="FROM:=TO",
                    help="ROS remapping passed to every node, e.g. wip/imu:=/real/imu")
    ap.add_argument("--record", default=None, metavar="DIR",
                    help="record every suite topic into the rosbag2 bag DIR (wip-record; "
                         "started and subscribed before the nodes)")
    ap.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"),
                    help="bag storage for --record")
    ap.add_argument("--max-bag-size", type=int, default=None, metavar="BYTES",
                    help="for --record: split the bag into files of this size (wip-record)")
    ap.add_argument("--max-bag-duration", type=float, default=None, metavar="S",
                    help="for --record: split the bag into files of this many seconds")
    ap.add_argument("--chunk-compression", default=None, choices=("zstd", "none"),
                    help="for --record: MCAP chunk compression (default zstd)")
    ap.add_argument("--foxglove", action="store_true",
                    help="also serve the run live to Foxglove at ws://127.0.0.1:8765 "
                         "(wip-foxglove, started once the nodes are active; turns the "
                         "markers on at 10 Hz unless ros.markers_hz is set)")
    ap.add_argument("--foxglove-arg", action="append", default=[], metavar="ARG",
                    help="for --foxglove: an option passed to wip-foxglove (repeatable; "
                         "--foxglove-arg=--no-sched-idle)")
    ap.add_argument("--netns", action="store_true",
                    help="run inside a private network namespace (loopback only)")
    ap.add_argument("--quiet", action="store_true", help="do not echo the nodes' stdout")
    ap.add_argument("--json", default=None, metavar="FILE",
                    help="also write the nodes' summaries as JSON to FILE")
    return ap


def load_config(args):
    """Return (the parameters, the overrides given); ParameterError naming what is wrong."""
    overrides = list(args.set)
    if args.mode:
        overrides.append(f"ros.mode={args.mode}")
    if args.duration is not None:
        overrides.append(f"ros.duration={args.duration!r}")
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    if args.foxglove and not any(o.startswith("ros.markers_hz=") for o in overrides):
        overrides.append(f"ros.markers_hz={FOXGLOVE_MARKERS_HZ!r}")
    cfg = ros_params.typed(ros_params.load(args.config, overrides))
    for r in args.remap:
        if ":=" not in r:
            raise params.ParameterError("--remap", r, "FROM:=TO")
    scheduling.check(cfg)
    if args.record and os.path.exists(args.record):
        raise params.ParameterError("--record", args.record, "a bag folder that does not "
                                    "exist yet (wip-record does not overwrite)")
    for path, option in ((args.trace, "--trace"), (args.json, "--json")):
        if path:
            output_folder(path, "wip-bringup", option)
    from wip_core.control.stability import check_gains     # numba: after the arguments
    gains = check_gains(cfg)
    if not gains.stable and not cfg.allow_unstable_gains:
        raise params.ParameterError("k1, k2, k3", (cfg.k1, cfg.k2, cfg.k3),
                                    f"gains with a stable loop: {gains.reason} (set "
                                    "allow_unstable_gains for experiments)")
    return cfg, overrides


def start_recorder(args, mode: str, env: dict, stop: threading.Event) -> Child:
    """Start wip-record and wait until it is subscribed; SystemExit(3) if it does not start."""
    split = [a for name in ("max_bag_size", "max_bag_duration", "chunk_compression")
             if getattr(args, name) is not None
             for a in ("--" + name.replace("_", "-"), str(getattr(args, name)))]
    recorder = Child("record", recorder_argv(args.record, args.storage, args.remap, mode, split),
                     env, True)
    while not recorder.ready.wait(0.1):
        if recorder.proc.poll() is not None or stop.is_set():
            print("wip-bringup: the recorder did not start", file=sys.stderr)
            raise SystemExit(3)
    return recorder


def run(args, cfg: params.Config, cl: dict, stop: threading.Event) -> tuple:
    """Start the recorder and the nodes, bring them up, spin until the plant ends.

    cl: the parameters that differ from the file (on each node's command line). Return the
    children (the recorder last, if any) and why the bring-up failed (None: it did not).
    """
    mode = cfg.ros.mode
    env = child_env()
    children: list[Child] = []
    recorder = manager = failed = None
    for k, v in env.items():
        if k.startswith(("ROS_", "RMW_")) or k == discovery.VARIABLE:
            os.environ[k] = v
    try:
        manager = Manager(node_names(args.remap))
        if args.record:
            recorder = start_recorder(args, mode, env, stop)
        for role, module in NODES:
            extra = {}
            if role == "plant" and args.trace:
                extra["ros.trace_csv"] = os.path.abspath(args.trace)
            if recorder is not None:
                extra["ros.recorders"] = 1      # every node waits until the recorder is matched
            extra["ros.autostart"] = False
            children.append(Child(role, node_argv(module, role, args.config, cl, args.remap,
                                                  mode, extra), env, not args.quiet))
        plant = children[0]
        failed = bring_up(manager, children, stop, cfg.ros.startup_timeout)
        if failed is None and args.foxglove:
            # Only now: a client's subscriptions are not taken for the nodes' own peers.
            children.append(Child("foxglove", [sys.executable, "-m", "wip_foxglove.cli",
                                               *args.foxglove_arg], env,
                                  not args.quiet))
        while failed is None and not stop.is_set() and plant.proc.poll() is None:
            manager.spin(0.1)
    finally:
        # The plant first, so its summary is that of the loop it ran; then the other nodes at
        # once (each takes a few tenths of a second to leave DDS).
        for c in children[:1]:
            c.stop(10.0)
        for c in children[1:]:
            if c.role != "foxglove":
                c.interrupt()
        for c in children[1:]:
            if c.role == "foxglove":
                # Its clients see the nodes' topics go (it looks at the graph every 0.5 s).
                time.sleep(FOXGLOVE_LAST_LOOK_S)
            c.stop(10.0)
        if manager is not None:
            manager.close()
        if recorder is not None:
            recorder.stop(30.0)     # after the nodes: it drains what they sent, then closes
            children.append(recorder)
    return children, failed


def report(args, cfg: params.Config, children: list, failed: str | None,
           wall: float) -> int:
    """Print the summary and the verdict; return the exit code."""
    summaries = {c.role: c.summary for c in children}
    recorder = next((c for c in children if c.role == "record"), None)
    rec_failed = None
    if recorder is not None:
        rec_failed = recording_line(recorder.summary, recorder.proc.returncode, args.record,
                                    cfg.ros.mode == "lockstep", cfg.T)
    print(format_summary(cfg, summaries, wall), flush=True)
    if rec_failed:
        print(rec_failed, flush=True)
    if failed:
        print(f"wip-bringup: {failed}", file=sys.stderr)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(summaries, fh, indent=1, default=float)
    pl = summaries.get("plant")
    if not pl or not pl.get("started"):
        print("wip-bringup: the loop did not run (a node failed to start or to connect; see "
              "the messages above)", file=sys.stderr)
        return 3
    if pl["fallen"]:
        return 1
    return 3 if rec_failed else 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    if args.netns:
        reexec_in_netns(argv)
    args.config = args.config or default_config()
    try:
        cfg, overrides = load_config(args)
    except params.ParameterError as e:
        print(f"wip-bringup: {e}", file=sys.stderr)
        return 2
    # What differs from the file goes on the command line, so the nodes see the same values.
    given = dict(params.parse_override(o) for o in overrides)
    cl = {k: cfg[k] for k in given}
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.monotonic()
    try:
        children, failed = run(args, cfg, cl, stop)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return report(args, cfg, children, failed, time.monotonic() - t0)


if __name__ == "__main__":
    sys.exit(main())
