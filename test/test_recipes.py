"""docs/recording.md's recipes run as written: the commands are read from its code blocks.

The two-shell lockstep recording (a recorder started first, then the bring-up: every message,
t = 0 included, without extra parameters), and the lockstep replay of that bag into an
observer node; an observer left in realtime mode says why it answers nothing.
"""
import os
import shlex
import signal
import subprocess
import sys
import time

import pytest

from conftest import ROOT

BIN = os.path.dirname(sys.executable)
DOC = os.path.join(ROOT, "docs", "recording.md")


def doc_commands() -> list[list[str]]:
    """Every command of the doc's bash blocks, continuation lines joined, comments dropped."""
    out, block, inside = [], "", False
    for line in open(DOC, encoding="utf-8"):
        if line.startswith("```"):
            inside = line.strip() == "```bash"
            continue
        if not inside:
            continue
        line = line.split(" #")[0].rstrip() if not line.lstrip().startswith("#") else ""
        if line.endswith("\\"):
            block += line[:-1] + " "
            continue
        block += line
        if block.strip():
            out.append(shlex.split(block))
        block = ""
    return out


def recipe(*head) -> list[str]:
    found = [c for c in doc_commands() if c[:len(head)] == list(head)]
    assert len(found) == 1, (head, found)
    cmd = found[0]
    return [os.path.join(BIN, cmd[0]), *cmd[1:]]


def start(cmd, cwd):
    return subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def wait_line(proc, text, timeout=120.0):
    end = time.monotonic() + timeout
    seen = []
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            break
        seen.append(line)
        if text in line:
            return
    raise AssertionError(f"no {text!r}: {''.join(seen)[-3000:]} {proc.stderr.read()[-3000:]}")


def stop(proc, timeout=60.0) -> tuple[str, str]:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """The doc's two shells: wip-record -o run2 ... first, then wip-bringup in lockstep."""
    cwd = tmp_path_factory.mktemp("recipe")
    os.symlink(os.path.join(ROOT, "config"), cwd / "config")
    rec = start(recipe("wip-record", "-o", "run2"), cwd)
    try:
        wait_line(rec, "recording to")
        time.sleep(1.0)          # a person types the second command a little later
        run = subprocess.run(recipe("wip-bringup", "--mode", "lockstep"), cwd=cwd,
                             capture_output=True, text=True, timeout=600)
        assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
        time.sleep(0.5)
    finally:
        out, err = stop(rec)
    assert rec.returncode == 0, err[-3000:]
    return cwd, out, run.stdout


def test_two_shell_recording_holds_every_message_t0_included(recorded):
    _cwd, out, run_out = recorded
    counts = {}
    for line in out.splitlines():
        name, _, n = line.strip().partition(": ")
        if name.startswith("/") and n.isdigit():
            counts[name] = int(n)
    assert len(counts) == 7, out
    # 60 model time units at dt = 0.1: 600 periods, 601 samples with t = 0
    assert set(counts.values()) == {601}, (counts, run_out[-2000:])


def test_lockstep_replay_into_an_observer_as_the_doc_says(recorded):
    cwd, _out, _run = recorded
    obs = start(recipe("wip-observer"), cwd)
    try:
        play = subprocess.run(recipe("wip-play", "run2"), cwd=cwd, capture_output=True,
                              text=True, timeout=600)
    finally:
        _o, obs_err = stop(obs)
    assert play.returncode == 0, play.stdout[-2000:] + play.stderr[-2000:]
    assert "lockstep steps answered 601, unanswered 0" in play.stdout, play.stdout[-2000:]


def test_an_observer_in_realtime_mode_says_why_a_lockstep_replay_gets_no_answer(recorded):
    cwd, _out, _run = recorded
    obs_cmd = recipe("wip-observer")
    k = obs_cmd.index("ros.mode:=lockstep")
    obs = start(obs_cmd[:k - 1] + obs_cmd[k + 1:], cwd)      # without -p ros.mode:=lockstep
    try:
        play = subprocess.run(recipe("wip-play", "run2") + ["--reply-timeout", "0.005"],
                              cwd=cwd, capture_output=True, text=True, timeout=600)
    finally:
        _o, obs_err = stop(obs)
    assert "unanswered" in play.stdout, play.stdout[-2000:]
    assert "replayed into a realtime observer? Start it with -p ros.mode:=lockstep" in obs_err, \
        obs_err[-3000:]
