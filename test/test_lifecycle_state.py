"""ManagedNode.state (tracked by its callbacks) against the node's own get_state service.

Driven as `ros2 lifecycle set` drives it: change_state requests from another node, a failing
configure among them. One process of its own (rclpy.init), in the test's network namespace.
"""
import json
import subprocess
import sys

from ros_util import needs_netns, ros_env

PROBE = r'''
import json, threading
import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import MultiThreadedExecutor
from wip_ros.managed import ManagedNode


class Probe(ManagedNode):
    fail_configure = 1

    def configure(self):
        if self.fail_configure:
            self.fail_configure -= 1
            raise RuntimeError("refused once")


rclpy.init()
node, asker = Probe("state_probe"), rclpy.create_node("state_asker")
ex = MultiThreadedExecutor(2)
ex.add_node(node)
ex.add_node(asker)
spinner = threading.Thread(target=ex.spin)
spinner.start()
change = asker.create_client(ChangeState, "/state_probe/change_state")
get = asker.create_client(GetState, "/state_probe/get_state")
assert change.wait_for_service(10) and get.wait_for_service(10)
T = Transition
steps = [("configure", T.TRANSITION_CONFIGURE), ("configure", T.TRANSITION_CONFIGURE),
         ("activate", T.TRANSITION_ACTIVATE), ("deactivate", T.TRANSITION_DEACTIVATE),
         ("activate", T.TRANSITION_ACTIVATE), ("deactivate", T.TRANSITION_DEACTIVATE),
         ("cleanup", T.TRANSITION_CLEANUP), ("configure", T.TRANSITION_CONFIGURE),
         ("activate", T.TRANSITION_ACTIVATE), ("shutdown", T.TRANSITION_ACTIVE_SHUTDOWN)]
out = [("start", None, node.state, get.call(GetState.Request(), 10).current_state.label)]
for name, tid in steps:
    ok = change.call(ChangeState.Request(transition=T(id=tid)), 10).success
    out.append((name, ok, node.state, get.call(GetState.Request(), 10).current_state.label))
print(json.dumps(out), flush=True)
# The spinning thread ends before the nodes and the context go: a process that exits while
# it still waits aborts ("terminate called without an active exception").
ex.shutdown()
spinner.join(10)
node.destroy_node()
asker.destroy_node()
rclpy.try_shutdown()
'''


@needs_netns
def test_the_tracked_state_is_the_one_the_node_reports_after_every_transition():
    r = subprocess.run([sys.executable, "-c", PROBE], env=ros_env(), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    for step, ok, tracked, reported in out:
        assert tracked == reported, (step, out)
    assert [o[1] for o in out[1:3]] == [False, True]          # the refused configure
    assert [o[3] for o in out] == ["unconfigured", "unconfigured", "inactive", "active",
                                   "inactive", "active", "inactive", "unconfigured", "inactive",
                                   "active", "finalized"]
