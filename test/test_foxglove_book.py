"""wip-foxglove without DDS: channel bookkeeping, refcounts, the client limit, flood, garbage.

wip_foxglove.book and param_names alone; wip_foxglove.gate in front of a plain TCP backend
and in front of the Foxglove SDK's own server, reached over raw sockets.
"""
import base64
import os
import socket
import struct
import threading
import time

import pytest

from wip_foxglove.book import ChannelBook
from wip_foxglove.gate import FloodMeter, Gate, listen_to_sdk
from wip_foxglove import param_names

STATE = ("/wip/true_state", ["sensor_msgs/msg/JointState"])
DIAG = ("/diagnostics", ["diagnostic_msgs/msg/DiagnosticArray"])


def test_channels_follow_the_graph_and_only_the_suites_topics():
    b = ChannelBook()
    opened, closed, refused = b.diff([STATE, DIAG, ("/rosout", ["rcl_interfaces/msg/Log"]),
                                      ("/parameter_events", ["x/msg/Y"]), ("/other", ["a/msg/B"])])
    assert opened == [("/diagnostics", DIAG[1][0]), ("/wip/true_state", STATE[1][0])]
    assert closed == [] and refused == []
    assert b.diff([STATE, DIAG]) == ([], [], [])               # nothing new: nothing done
    opened, closed, _ = b.diff([STATE])
    assert opened == [] and closed == ["/diagnostics"]
    # A type change closes and reopens; a second type refuses the topic until it is single again.
    assert b.diff([("/wip/true_state", ["std_msgs/msg/String"])]) == (
        [("/wip/true_state", "std_msgs/msg/String")], ["/wip/true_state"], [])
    two = ("/wip/true_state", ["std_msgs/msg/String", "sensor_msgs/msg/JointState"])
    opened, closed, refused = b.diff([two])
    assert closed == ["/wip/true_state"] and opened == [] and refused[0][0] == "/wip/true_state"
    assert b.diff([two]) == ([], [], [])                       # refused once, not every look
    assert b.diff([STATE])[0] == [STATE[0:1] + (STATE[1][0],)]
    assert ChannelBook(include=r".*", exclude=r"^/wip/").diff([STATE, DIAG])[0] == [
        ("/diagnostics", DIAG[1][0])]


def test_a_dds_subscription_lives_from_the_first_holder_to_the_last():
    b = ChannelBook()
    b.diff([STATE, DIAG])
    assert b.held() == []
    assert b.subscribe(1, "/wip/true_state") is True           # first: make the DDS one
    assert b.subscribe(2, "/wip/true_state") is False
    assert b.subscribe(2, "/diagnostics") is True
    assert b.held() == ["/diagnostics", "/wip/true_state"]
    assert b.unsubscribe(1, "/wip/true_state") is False        # client 2 still holds it
    assert b.unsubscribe(1, "/wip/true_state") is False        # twice: no underflow
    assert b.unsubscribe(2, "/wip/true_state") is True         # the last: destroy it
    assert b.held() == ["/diagnostics"]
    assert b.subscribe(3, "/nowhere") is False and b.counts["subscribe_unknown_channel"] == 1
    b.diff([STATE])                                            # /diagnostics left the graph
    assert b.held() == [] and b.unsubscribe(2, "/diagnostics") is False


def test_the_client_limit_and_the_sdk_events_are_counted():
    with pytest.raises(ValueError):
        ChannelBook(max_clients=0)
    b = ChannelBook(max_clients=2)
    assert b.admit() and b.admit() and not b.admit()
    b.leave("flooding")
    assert b.admit()
    assert (b.counts["clients_admitted"], b.counts["clients_refused"],
            b.counts["clients_flooding"]) == (3, 1, 1)
    assert b.sdk_event("Invalid message from 127.0.0.1:5: key must be a string") == \
        "invalid_message"
    assert b.sdk_event("Error receiving from client 127.0.0.1:5: WebSocket protocol error: "
                       "Connection reset without closing handshake") == "reset_mid_connection"
    assert b.sdk_event("Error sending message to client 127.0.0.1:5: IO error: Connection reset "
                       "by peer (os error 104)") == "send_error"
    assert b.sdk_event("Connection closed with error: IO error: Broken pipe") == \
        "closed_with_error"
    assert b.sdk_event("Started server on 127.0.0.1:1") is None
    assert b.summary()["invalid_message"] == 1


def test_parameter_names_split_at_the_node_and_values_take_the_declared_type():
    assert param_names.split_name("/wip_pid.k1") == ("/wip_pid", "k1")
    assert param_names.split_name("/robot/wip_pid.ros.watchdog_timeout") == (
        "/robot/wip_pid", "ros.watchdog_timeout")
    for bad in ("wip_pid.k1", "/wip_pid", "/wip_pid.", "/.k1"):
        with pytest.raises(param_names.BadParameter):
            param_names.split_name(bad)
    # JSON's -1 for a JavaScript -1.0: the double it was meant to be.
    k1 = param_names.coerce("k1", -1, "double")
    assert k1 == -1.0 and isinstance(k1, float)
    assert param_names.coerce("n", 3.0, "integer") == 3
    assert param_names.coerce("b", True, "bool") is True
    assert param_names.coerce("v", [1, 2.5], "double_array") == [1.0, 2.5]
    for name, value, ty in (("k1", True, "double"), ("k1", "2", "double"),
                            ("k1", float("nan"), "double"), ("n", 2.5, "integer"),
                            ("b", 1, "bool"), ("s", 1, "string"), ("k1", None, "double"),
                            ("v", 1.0, "double_array"), ("x", b"1", "byte_array")):
        with pytest.raises(param_names.BadParameter) as e:
            param_names.coerce(name, value, ty)
        assert str(e.value).startswith(name) and "\n" not in str(e.value)


def test_flood_meter_counts_bytes_per_window():
    now = [0.0]
    m = FloodMeter(100, 1.0, clock=lambda: now[0])
    assert not m.add(60) and not m.add(40) and m.add(1)
    now[0] = 1.5
    assert not m.add(100)


class Echo:
    """A TCP backend that echoes (stands for the SDK's server)."""

    def __init__(self):
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        threading.Thread(target=self.serve, daemon=True).start()

    def serve(self):
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            threading.Thread(target=self.echo, args=(c,), daemon=True).start()

    @staticmethod
    def echo(c):
        with c:
            while True:
                try:
                    data = c.recv(65536)
                except OSError:
                    return
                if not data:
                    return
                c.sendall(data)


def wait(cond, what, timeout=5.0):
    end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < end, what
        time.sleep(0.01)


def test_the_gate_relays_refuses_beyond_the_limit_and_cuts_a_flood():
    backend = Echo()
    book = ChannelBook(max_clients=2)
    logs = []
    gate = Gate(book, "127.0.0.1", 0, backend.port, logs.append, flood_bytes=1 << 20)
    port = gate.start()
    try:
        a = socket.create_connection(("127.0.0.1", port), 5)
        b = socket.create_connection(("127.0.0.1", port), 5)
        a.sendall(b"hello")
        assert a.recv(100) == b"hello"                         # relayed unchanged
        wait(lambda: book.clients == 2, "two admitted")
        c = socket.create_connection(("127.0.0.1", port), 5)
        c.settimeout(5)
        reply = c.recv(1000)
        assert reply.startswith(b"HTTP/1.1 503") and b"client limit 2" in reply
        assert c.recv(100) == b""                              # and closed
        assert book.counts["clients_refused"] == 1 and "limit of 2" in logs[-1]
        b.close()                                              # a client leaving frees a place
        wait(lambda: book.clients == 1, "one left")
        d = socket.create_connection(("127.0.0.1", port), 5)
        d.settimeout(5)
        chunk = os.urandom(64 * 1024)
        with pytest.raises(OSError):
            for _ in range(200):                               # 12.5 MiB at once: a flood
                d.sendall(chunk)
                while True:                                    # the echo back, drained
                    d.setblocking(False)
                    try:
                        if not d.recv(1 << 20):
                            raise ConnectionResetError("closed")
                    except BlockingIOError:
                        break
                    finally:
                        d.setblocking(True)
        wait(lambda: book.counts["clients_flooding"] == 1, "the flood counted")
        assert "cut off" in logs[-1]
        a.sendall(b"still")                                    # the others are unaffected
        assert a.recv(100) == b"still"
    finally:
        gate.stop()


def ws_connect(port, protocols="foxglove.websocket.v1, foxglove.sdk.v1"):
    """A raw WebSocket handshake; return the socket and the server's first text frame."""
    s = socket.create_connection(("127.0.0.1", port), 5)
    s.settimeout(5)
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
               f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
               f"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: {protocols}\r\n\r\n"
               ).encode())
    head = b""
    while b"\r\n\r\n" not in head:
        head += s.recv(1)
    return s, head.decode()


def ws_frame(payload: bytes, opcode=1) -> bytes:
    mask = os.urandom(4)
    n = len(payload)
    head = bytes([0x80 | opcode]) + (bytes([0x80 | n]) if n < 126
                                     else bytes([0x80 | 126]) + struct.pack(">H", n))
    return head + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(payload))


def test_garbage_and_a_client_gone_mid_frame_are_counted_through_the_sdk():
    foxglove = pytest.importorskip("foxglove")
    book = ChannelBook(max_clients=1)
    lock = threading.Lock()
    warnings = []
    listen_to_sdk(book, lock, warnings.append)
    server = foxglove.start_server(host="127.0.0.1", port=0, context=foxglove.Context())
    gate = Gate(book, "127.0.0.1", 0, server.port, warnings.append, lock=lock)
    port = gate.start()
    try:
        s, head = ws_connect(port)
        assert " 101 " in head.splitlines()[0] and "foxglove.sdk.v1" in head
        second, head2 = ws_connect(port)                       # over the limit of one
        assert head2.startswith("HTTP/1.1 503")
        s.sendall(ws_frame(b"{not json"))
        s.sendall(ws_frame(b"\x01\x02", opcode=2))
        wait(lambda: book.counts["invalid_message"] == 2, "garbage counted")
        # A frame announcing 4096 bytes, three of them sent, and the client gone.
        s.sendall(bytes([0x81, 0xFE, 0x10, 0x00, 1, 2, 3, 4]) + b"abc")
        s.close()
        wait(lambda: book.counts["reset_mid_connection"] == 1 and book.clients == 0,
             "the vanished client counted")
        assert any("invalid_message: 2 so far" in w for w in warnings)
        again, head3 = ws_connect(port)                        # the server still serves
        assert " 101 " in head3.splitlines()[0]
        again.close()
    finally:
        gate.stop()
        server.stop()


@pytest.mark.parametrize("flags, policy, nice", [([], os.SCHED_IDLE, 0),
                                                 (["--no-sched-idle"], os.SCHED_OTHER, 10)])
def test_the_server_yields_the_cpu_to_the_loop_in_every_thread(flags, policy, nice):
    import subprocess
    import sys
    probe = ("import os, sys, threading\n"
             "from wip_foxglove.cli import build_parser\n"
             "from wip_ros.scheduling import yield_to_loop\n"
             "o = build_parser().parse_args(sys.argv[1:])\n"
             "assert yield_to_loop(o.sched_idle, o.nice) == ''\n"
             "got = []\n"
             "t = threading.Thread(target=lambda: got.append((os.sched_getscheduler(0), "
             "os.getpriority(os.PRIO_PROCESS, 0))))\n"
             "t.start(); t.join()\n"
             "print(os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, 0), *got[0])\n")
    r = subprocess.run([sys.executable, "-c", probe, *flags], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    base = os.getpriority(os.PRIO_PROCESS, 0)
    assert r.stdout.split() == [str(policy), str(base + nice)] * 2, r.stdout
