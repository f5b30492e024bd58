"""The plant's one commander (wip_ros.commander), without DDS."""
from wip_ros.commander import ERROR, OK, CommandGuard, Endpoint, qualify

PID = Endpoint("/wip_pid", "aa", True)
TELEOP = Endpoint("/teleop", "bb", False)
OTHER_PID = Endpoint("/my_pid", "cc", True)


def test_names_are_qualified_as_the_graph_reports_them():
    assert qualify("wip_pid", "/") == "/wip_pid"
    assert qualify("wip_pid", "/robot") == "/robot/wip_pid"
    assert qualify("/robot/pid", "/") == "/robot/pid"
    assert qualify("", "/robot") == ""


def test_only_the_controller_is_ok_and_its_commands_are_taken():
    g = CommandGuard("/wip_pid")
    assert g.endpoints([PID]) == ([], [])
    assert g.accept() and not g.watching
    assert g.status()[0] == OK


def test_another_publisher_is_an_error_naming_it_and_its_samples_are_refused():
    g = CommandGuard("/wip_pid")
    came, went = g.endpoints([PID, TELEOP])
    assert came == [TELEOP] and went == [] and g.watching
    g.settle(monitor_matched=False)          # the monitor is not matched yet: nothing counted
    for _ in range(3):
        g.seen()                             # the monitor sees the controller's ...
        assert g.accept()                    # ... which the bound reader takes
    for _ in range(5):
        g.seen()                             # and the teleop's, which never reach it
    g.settle(monitor_matched=True)
    level, message, values = g.status()
    assert level == ERROR and "/teleop publishes commands (refused: 5)" in message
    assert values["command.refused./teleop"] == 5
    g.settle(monitor_matched=True)           # counted once
    assert g.refused["/teleop"] == 5
    assert g.endpoints([PID]) == ([], [TELEOP])
    assert g.status()[0] == OK and g.refused["/teleop"] == 5   # the count stays in the summary


def test_counts_restart_until_the_monitor_sees_every_publisher():
    g = CommandGuard("/wip_pid")
    g.endpoints([PID, TELEOP])
    g.accept()                               # taken before the monitor matched the controller
    g.settle(monitor_matched=False)
    g.seen()
    g.accept()
    g.settle(monitor_matched=True)
    assert sum(g.refused.values()) == 0


def test_another_contract_publisher_cannot_be_told_apart_and_says_so():
    g = CommandGuard("/wip_pid")
    g.endpoints([PID, OTHER_PID])
    level, message, _ = g.status()
    assert level == ERROR and "/my_pid offers the command contract" in message


def test_without_the_controller_contract_commands_are_refused():
    g = CommandGuard("/wip_pid")
    g.endpoints([OTHER_PID])
    assert not g.accept() and g.not_controller == 1


def test_open_plant_takes_every_publisher():
    g = CommandGuard("")
    g.endpoints([TELEOP, OTHER_PID])
    assert g.accept() and not g.watching and g.status()[0] == OK


def test_a_publisher_the_graph_has_not_named_yet_is_neither_refused_nor_reported():
    g = CommandGuard("/wip_pid")
    unnamed = Endpoint("_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_", "dd", True)
    assert g.endpoints([unnamed]) == ([], [])
    assert g.accept() and g.status()[0] == OK and not g.watching
    g.endpoints([PID])                       # the graph caught up: it is the controller
    assert g.accept() and g.status()[0] == OK


def test_the_controllers_first_command_before_the_graph_read_is_taken():
    """The PID's first command can come before the plant's periodic graph read has seen the
    PID: the guard reads the graph then, and takes it instead of refusing it."""
    g = CommandGuard("/wip_pid")
    looks = []

    def look():
        looks.append(1)
        g.endpoints([PID])
    assert g.accept(look, now=0.0) and g.not_controller == 0 and looks == [1]
    assert g.accept(look, now=0.001) and looks == [1]     # present: no further look


def test_a_strangers_flood_costs_one_graph_read_per_look_period():
    from wip_ros.commander import LOOK_PERIOD_S
    g = CommandGuard("/wip_pid")
    looks = []

    def look():
        looks.append(1)
        g.endpoints([OTHER_PID])
    for i in range(100):                     # 100 samples within one look period
        assert not g.accept(look, now=i * LOOK_PERIOD_S / 100)
    assert looks == [1] and g.not_controller == 100
    assert not g.accept(look, now=LOOK_PERIOD_S) and looks == [1, 1]
