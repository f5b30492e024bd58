"""Misuse as a user commits it, through the console scripts in .venv/bin: typos in parameter
names, --help, stray arguments, bad values; each gets one line and the documented exit code
(docs/ros.md, "Exit codes"): 0 done, 1 the pendulum fell, 2 bad input caught before anything
started, 3 a node or the recorder failed."""
import math
import os
import re
import signal
import subprocess
import sys
import time

import pytest

from conftest import CONFIG, ROOT

BIN = os.path.dirname(sys.executable)
ROBOT = os.path.join(ROOT, "config", "robot.yaml")
SCRIPTS = ("wip-simulate", "wip-plot", "wip-plant", "wip-observer", "wip-pid", "wip-bringup",
           "wip-record", "wip-play", "wip-bag-recover", "wip-analyze", "wip-animate",
           "wip-montecarlo")
EXIT_LINE = "exit status: 0 done; 1 the pendulum fell; 2 bad input"


def run(*args, cwd=ROOT, timeout=120):
    """Run a console script; a command that does not end in time fails the test."""
    return subprocess.run([os.path.join(BIN, args[0]), *args[1:]], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)


def one_line_error(r, *words):
    """Exit 2 with one line on stderr, no traceback, naming each of words."""
    err = r.stderr.strip()
    assert r.returncode == 2, (r.returncode, r.stdout[-2000:], err[-2000:])
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, (w, err)
    return err


@pytest.fixture(scope="module")
def short_csv(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "short.csv"
    # The first run compiles the numba core (a minute or more on a loaded machine).
    r = run("wip-simulate", "--config", CONFIG, "--duration", "20", "--out", str(out),
            timeout=900)
    assert r.returncode == 0, r.stderr
    return str(out)


# -- 1. a parameter name no node declares --------------------------------------------------
def robot_typo(tmp_path) -> str:
    text = open(ROBOT, encoding="utf-8").read()
    assert "mount_distance:" in text
    path = tmp_path / "robot_typo.yaml"
    path.write_text(text.replace("mount_distance:", "mount_distanse:"))
    return str(path)


@pytest.mark.parametrize("node", ["wip-observer", "wip-pid", "wip-plant"])
def test_robot_yaml_with_a_misspelt_name_is_refused_naming_the_right_one(tmp_path, node):
    r = run(node, "--ros-args", "--params-file", robot_typo(tmp_path), timeout=90)
    one_line_error(r, "sensors.mount_distanse", "did you mean 'sensors.mount_distance'?",
                   "robot_typo.yaml")


def test_a_misspelt_minus_p_is_refused(tmp_path):
    r = run("wip-pid", "--ros-args", "--params-file", ROBOT, "-p", "ros.watchdog_timout:=0.5",
            timeout=90)
    one_line_error(r, "ros.watchdog_timout", "'ros.watchdog_timeout'", "-p")


def test_names_of_other_nodes_groups_pass_in_a_shared_file():
    """robot.yaml's /** section holds the observer's sensors.* and observer.*: the PID, which
    declares neither, takes the file (the ROS-free check, then the real node below)."""
    from wip_ros import node_args
    node_args.check_names(["wip-pid", "--ros-args", "--params-file", ROBOT, "-p",
                           "wip_pid:k1:=2.0", "-p", "use_sim_time:=true"])
    with pytest.raises(ValueError, match="did you mean 'k1'"):
        node_args.check_names(["wip-pid", "--ros-args", "-p", "wip_pid:kk1:=2.0"])


def _start(node, *ros_args):
    return subprocess.Popen([os.path.join(BIN, node), "--ros-args", *ros_args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _stop(proc) -> tuple[str, str]:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()


def test_ros2_param_set_of_a_misspelt_or_foreign_name_is_refused_with_a_reason():
    """The set_parameters service (what `ros2 param set` calls) on a running PID."""
    import rclpy
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    proc = _start("wip-pid", "--params-file", ROBOT)
    rclpy.init()
    node = rclpy.create_node("misuse_param_client")
    try:
        cli = node.create_client(SetParameters, "/wip_pid/set_parameters")
        end = time.monotonic() + 90
        while not cli.service_is_ready() and time.monotonic() < end:
            assert proc.poll() is None, _stop(proc)
            rclpy.spin_once(node, timeout_sec=0.2)
        assert cli.service_is_ready(), "no /wip_pid/set_parameters"

        def set_one(name, value):
            req = SetParameters.Request(parameters=[Parameter(name=name, value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE, double_value=value))])
            # A service is ready for the client before the server's reply can reach it (DDS
            # matches the two directions one by one): a first request's reply can be lost, and
            # the client asks again, as `ros2 param set` run twice would.
            for _ in range(3):
                fut = cli.call_async(req)
                rclpy.spin_until_future_complete(node, fut, timeout_sec=10)
                if fut.done():
                    return fut.result().results[0]
                cli.remove_pending_request(fut)
            raise AssertionError(f"no reply to set_parameters {name} in 3 tries")

        typo = set_one("ros.watchdog_timout", 0.5)
        assert not typo.successful and "did you mean 'ros.watchdog_timeout'?" in typo.reason
        foreign = set_one("sensors.mount_distance", 0.4)
        assert not foreign.successful and "another node" in foreign.reason, foreign.reason
        ok = set_one("k1", 1.8)
        assert ok.successful, ok.reason
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        out, err = _stop(proc)
    assert proc.returncode == 0, err[-3000:]


# -- 2. --help, and arguments outside --ros-args ------------------------------------------
@pytest.mark.parametrize("script", SCRIPTS)
def test_help_prints_usage_and_the_exit_codes(script):
    r = run(script, "--help", timeout=90)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.startswith("usage:") and EXIT_LINE in " ".join(r.stdout.split()), r.stdout
    if script in ("wip-plant", "wip-observer", "wip-pid"):
        assert "-h" in run(script, "-h", timeout=90).stdout


def test_a_node_help_creates_no_dds_participant(monkeypatch, capsys):
    import rclpy

    from wip_ros import runtime
    from wip_sim_node.plant_node import PlantNode

    def no_init(*a, **k):
        raise AssertionError("rclpy.init called for --help")

    monkeypatch.setattr(rclpy, "init", no_init)
    assert runtime.run(PlantNode, "wip-plant", ["wip-plant", "--help"]) == 0
    assert "parameters: model, control" in capsys.readouterr().out
    assert runtime.run(PlantNode, "wip-plant", ["wip-plant", "--params-file", "x.yaml"]) == 2
    assert "did you mean --ros-args --params-file x.yaml?" in capsys.readouterr().err


def test_a_forgotten_ros_args_is_an_error_with_a_hint():
    r = run("wip-observer", "--params-file", ROBOT, timeout=90)
    one_line_error(r, "outside --ros-args", "did you mean --ros-args --params-file")
    r = run("wip-pid", "--verbose", timeout=90)
    one_line_error(r, "'--verbose'", "--ros-args")


# -- 3. exit codes and no tracebacks --------------------------------------------------------
def test_bringup_refuses_a_cpu_the_machine_lacks_before_starting(tmp_path):
    cpu = max(os.sched_getaffinity(0)) + 5
    t0 = time.monotonic()
    r = run("wip-bringup", "--config", CONFIG, "--mode", "lockstep", "--duration", "1",
            "--set", f"ros.cpu={cpu}", cwd=tmp_path, timeout=120)
    one_line_error(r, "ros.cpu", str(cpu))
    assert "[plant]" not in r.stdout and time.monotonic() - t0 < 60


def test_bringup_refuses_an_existing_bag(tmp_path):
    (tmp_path / "bag").mkdir()
    r = run("wip-bringup", "--config", CONFIG, "--mode", "lockstep", "--duration", "1",
            "--record", str(tmp_path / "bag"), cwd=tmp_path, timeout=120)
    one_line_error(r, "--record", "does not exist yet")
    assert "[plant]" not in r.stdout


def test_montecarlo_unreachable_scheduler_is_one_line(tmp_path):
    pytest.importorskip("dask.distributed")
    r = run("wip-montecarlo", "--config", CONFIG, "--backend", "dask", "--scheduler",
            "tcp://127.0.0.1:9", "--levels", "0.003", "--trajectories", "2", "--duration", "5",
            "--no-law", "--no-plots", "--out-dir", str(tmp_path), cwd=tmp_path, timeout=240)
    one_line_error(r, "tcp://127.0.0.1:9", "cannot reach the dask scheduler")


@pytest.mark.parametrize("args, words", [
    (("--include", "("), ("--include", "not a regular expression")),
    (("--exclude", "[a"), ("--exclude",)),
    (("--duration", "-1"), ("--duration",)),
    (("--duration", "nan"), ("--duration",)),
    (("--max-messages", "-3"), ("--max-messages",)),
    (("--topics", "/x:sensor_msgs/msg/Imuu"), ("sensor_msgs/msg/Imuu", "no message type")),
    (("--topics", "/x:sensor_msgs/Imu"), ("sensor_msgs/Imu",)),
])
def test_record_refuses_bad_arguments_at_once(tmp_path, args, words):
    t0 = time.monotonic()
    r = run("wip-record", "-o", str(tmp_path / "bag"), *args, cwd=tmp_path, timeout=60)
    err = one_line_error(r, *words)
    assert "AMENT_PREFIX_PATH" not in err and time.monotonic() - t0 < 30
    assert not (tmp_path / "bag").exists()


# -- 4. every argument validated ------------------------------------------------------------
@pytest.mark.parametrize("option, value", [("--rate", "nan"), ("--rate", "-1"),
                                           ("--clock", "inf"), ("--reply-timeout", "nan")])
def test_play_refuses_bad_numbers(tmp_path, option, value):
    r = run("wip-play", str(tmp_path / "no_bag"), option, value, cwd=tmp_path, timeout=60)
    one_line_error(r, option)


def test_analyze_refuses_a_bad_dt_and_a_misspelt_set(short_csv, tmp_path):
    one_line_error(run("wip-analyze", short_csv, "--dt", "-1", "--no-plots"), "--dt")
    one_line_error(run("wip-analyze", short_csv, "--set", "observer.methd=x", "--no-plots"),
                   "observer.methd", "did you mean 'observer.method'?")


@pytest.mark.parametrize("setting, option", [("observer.method=ukf", "--observer"),
                                             ("sensors.model=datasheet", "--noise"),
                                             ("sensors.error_bound=0.1", "--levels")])
def test_montecarlo_refuses_a_set_its_own_options_replace(tmp_path, setting, option):
    r = run("wip-montecarlo", "--config", CONFIG, "--set", setting, "--trajectories", "2",
            "--out-dir", str(tmp_path / "mc"), cwd=tmp_path, timeout=120)
    one_line_error(r, setting, option)
    assert not (tmp_path / "mc").exists()


def test_a_missing_output_folder_is_created_and_said(short_csv, tmp_path):
    out = tmp_path / "new" / "dir" / "b.csv"
    r = run("wip-simulate", "--config", CONFIG, "--duration", "1", "--out", str(out))
    assert r.returncode == 0 and out.exists(), r.stderr
    assert f"created the folder {out.parent}" in r.stderr
    figs = tmp_path / "figs" / "here"
    r = run("wip-plot", short_csv, "--out-dir", str(figs))
    assert r.returncode == 0 and f"created the folder {figs}" in r.stderr, r.stderr
    r = run("wip-analyze", short_csv, "--no-law", "--out-dir", str(tmp_path / "an" / "x"))
    assert r.returncode == 0 and "created the folder" in r.stderr, r.stderr
    r = run("wip-simulate", "--config", CONFIG, "--duration", "1", "--out", "/proc/no/b.csv")
    one_line_error(r, "/proc/no/b.csv", "--out")


# -- 6. output a person reads ---------------------------------------------------------------
def test_analyze_on_a_short_run_says_why_in_one_line_and_skips_the_law(short_csv):
    r = run("wip-analyze", short_csv, "--no-plots")
    assert r.returncode == 0, r.stderr
    why = [ln for ln in r.stdout.splitlines() if "too short" in ln]
    assert len(why) == 1 and "the dwell-time law is skipped" in why[0], r.stdout
    assert "law:" not in r.stdout and "dwell-time law (" not in r.stdout, r.stdout
    assert "cannot test 2 dt" not in r.stdout


def test_allowed_reads_as_english():
    from wip_ros import ros_params
    with pytest.raises(ValueError) as e:
        ros_params.SPECS["ros.recorders"].check(-1)
    assert "allowed an int in [0, 100]" in str(e.value)


def test_dwell_intervals_are_clipped_to_what_can_be():
    from wip_core.analysis import dwell
    st = dwell.summarize([1, 1, 1, 1, 9], 0.1)
    lo, hi = st.ci_time
    assert math.isclose(lo, 0.1) and hi > st.mean_time   # a visit lasts one sample at least


def test_the_phase_inset_leaves_the_main_tick_labels_readable():
    """Stops in a small part of a wide loop: the zoom inset is drawn, and neither it nor its
    own tick labels cover a tick label of the panel it sits in."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from wip_tools import plot

    t = np.linspace(0, 200, 4001)
    bd = 0.5 * np.cos(2 * np.pi * t / 400)
    contact = np.sign(bd)
    stuck = np.abs(bd) < 0.01
    bd[stuck], contact[stuck] = 0.0, 0
    d = {"t": t, "beta": np.cumsum(bd) * (t[1] - t[0]), "beta_dot": bd,
         "alpha": 0.01 * np.sin(t), "contact": contact}
    fig, _ = plot.paper_figure(d)
    FigureCanvasAgg(fig).draw()
    r = fig.canvas.get_renderer()
    insets = [(ax, ins) for ax in fig.axes for ins in ax.child_axes]
    assert insets
    for ax, ins in insets:
        box = ins.get_tightbbox(r)
        covered = [lab.get_text() for lab in ax.get_xticklabels() + ax.get_yticklabels()
                   if lab.get_text() and box.overlaps(lab.get_window_extent(r))]
        assert not covered, covered


def test_montecarlo_curves_of_coinciding_settings_are_told_apart(tmp_path, monkeypatch):
    """Three relative-error settings with the same ratios: each curve its own marker and
    line style, and their points side by side."""
    import numpy as np
    from matplotlib.figure import Figure

    from wip_tools import montecarlo

    saved = []
    monkeypatch.setattr(Figure, "savefig", lambda self, *a, **k: saved.append(self))
    cells = [montecarlo.Cell(i, "paper_relative", lv, 0.1)
             for i, lv in enumerate((0.003, 0.02, 0.05))]
    rows = [{"source": s, "dt": 0.1, "noise": c.noise, "level": c.level, "width": w,
             "visits": 10, "mean_time": 0.4, "ci_low": 0.3, "ci_high": 0.5,
             "predicted_mean_time": math.nan}
            for s in ("true", "observed") for c in cells for w in (0.005, 0.01)]

    class Res:
        hist_true = np.ones((1, 1, 5))

    montecarlo.plot(cells, {c.index: Res for c in cells}, rows, [0.005], str(tmp_path), 4)
    ratio = saved[0].axes[0]
    curves = [c.lines[0] for c in ratio.containers if c.get_label().startswith("paper_rel")]
    assert len(curves) == 3
    assert len({(ln.get_marker(), ln.get_linestyle()) for ln in curves}) == 3
    assert len({tuple(ln.get_xdata()) for ln in curves}) == 3
    dist = [ln for ln in saved[-1].axes[0].get_lines()
            if ln.get_label().startswith("paper_relative")]
    assert len({(ln.get_marker(), ln.get_linestyle()) for ln in dist}) == 3


def test_a_node_summary_at_a_terminal_is_lines_and_to_a_pipe_json(capsys):
    from wip_ros.contract import SUMMARY_PREFIX
    from wip_ros.runtime import print_summary
    s = {"commands": 12, "latency_p50_ms": 0.123456, "scheduling": {"cpu": -1}}
    print_summary("wip-pid", s, tty=True)
    out = capsys.readouterr().out
    assert out.splitlines()[:3] == ["wip-pid: summary", "  commands: 12",
                                    "  latency_p50_ms: 0.1235"] and "{" not in out
    print_summary("wip-pid", s, tty=False)
    assert capsys.readouterr().out.startswith(SUMMARY_PREFIX + '{"node": "wip-pid"')


def test_stop_counts_of_the_summary_and_the_plots_agree(tmp_path):
    """The README's paper run: the summary says how many stops a control instant sees, the
    number wip-plot marks."""
    out = tmp_path / "paper.csv"
    r = run("wip-simulate", "--config", CONFIG, "--duration", "2600", "--set",
            "observer.method=inversion", "--set", "sensors.model=paper_relative", "--out",
            str(out), timeout=900)
    assert r.returncode == 0, r.stderr
    p = run("wip-plot", str(out), "--out-dir", str(tmp_path))
    assert p.returncode == 0, p.stderr
    marked = {re.search(r"(\d+) stops? and", ln).group(1) for ln in p.stdout.splitlines()
              if "_paper." in ln}
    assert len(marked) == 1, p.stdout
    line = [ln for ln in r.stdout.splitlines() if "wheel stops=" in ln][0]
    total = line.split("wheel stops=")[1].split()[0]
    shown = line.split("(")[1].split()[0] if "(" in line else total
    assert shown == marked.pop(), (line, p.stdout)


def test_the_pids_own_first_commands_are_not_refused_by_the_plant(tmp_path):
    """The three nodes started by hand (each configures and activates itself), lockstep: the
    plant takes the PID's commands from the first one, no not_controller rejection."""
    import json

    from wip_ros.contract import SUMMARY_PREFIX
    common = ["--params-file", CONFIG, "-p", "ros.mode:=lockstep"]
    plant = _start("wip-plant", *common, "-p", "ros.duration:=5.0")
    others = [_start("wip-observer", *common), _start("wip-pid", *common, "-p",
                                                      "use_sim_time:=true")]
    try:
        out, err = plant.communicate(timeout=300)
    finally:
        for proc in others:
            _stop(proc)
        if plant.poll() is None:
            out, err = _stop(plant)
    assert plant.returncode == 0, err[-3000:]
    line = [ln for ln in out.splitlines() if ln.startswith(SUMMARY_PREFIX)][-1]
    s = json.loads(line[len(SUMMARY_PREFIX):])
    assert s["started"] and s["rejected_by_kind"] == {}, (s, err[-3000:])
    assert "not_controller" not in err, err[-3000:]
