"""Managed (lifecycle) nodes: what the plant, the observer and the PID share.

Each node declares its parameters when it is built (a bad value stops it there, naming the
parameter) and makes its ROS entities in configure(): its publishers are lifecycle publishers,
silent unless the node is active. activate() starts the node's work and deactivate() stops
it; /diagnostics is published in every state and says which. With ros.autostart the node
configures and activates itself, as a driver run alone is expected to; wip-bringup and the
launch file leave it unconfigured and drive the transitions through the standard
lifecycle_msgs services (`ros2 lifecycle set /wip_pid deactivate`).
"""
from __future__ import annotations

from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE
# The primary state each transition reaches when its callback succeeds, as the lifecycle
# design fixes them (design.ros2.org/articles/node_lifecycle.html); a failed callback
# returns to the state it started from.
REACHES = {"configure": "inactive", "activate": "active", "deactivate": "inactive",
           "cleanup": "unconfigured", "shutdown": "finalized", "error": "unconfigured"}


class ManagedNode(LifecycleNode):
    role: str | None = None     # its place in the loop (wip_ros.scheduling.CHAIN_RANK)

    def __init__(self, name: str):
        self._label = "unconfigured"
        super().__init__(name)
        self.done = False
        self.activations = 0

    # -- what a node implements (plain methods; an exception fails the transition, logged) ----
    def configure(self) -> None:
        pass

    def activate(self) -> None:
        pass

    def deactivate(self) -> None:
        pass

    def cleanup(self) -> None:
        pass

    def finish(self) -> None:
        """At the process's end (wip_ros.runtime.run), after spinning."""

    def exit_code(self) -> int:
        return 0

    # -- rclpy's transition callbacks ----------------------------------------------------------
    def _do(self, what: str, fn) -> TransitionCallbackReturn:
        try:
            fn()
        except Exception as e:  # rclpy would turn it into a silent ERROR transition
            self.get_logger().error(f"{what} failed: {e}")
            return FAILURE
        return self._reached(what, SUCCESS)

    def _reached(self, transition: str, ret) -> TransitionCallbackReturn:
        if ret == SUCCESS:
            self._label = REACHES[transition]
        return ret

    def on_configure(self, state) -> TransitionCallbackReturn:
        return self._do("configure", self.configure)

    def on_activate(self, state) -> TransitionCallbackReturn:
        ret = super().on_activate(state)          # enables the lifecycle publishers
        if ret != SUCCESS:
            return ret
        self.activations += 1
        return self._do("activate", self.activate)

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        ret = self._do("deactivate", self.deactivate)
        super().on_deactivate(state)
        return ret

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        return self._do("cleanup", self.cleanup)

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        label = state.label
        if label == "active":
            self._do("deactivate", self.deactivate)
        if label in ("active", "inactive"):
            self._do("cleanup", self.cleanup)
        return self._reached("shutdown", SUCCESS)

    def on_error(self, state) -> TransitionCallbackReturn:
        return self._reached("error", super().on_error(state))

    @property
    def state(self) -> str:
        """The lifecycle state's label: unconfigured, inactive, active, finalized.

        The primary state reached last (during a transition: the one it started from),
        tracked by the callbacks, since rclpy's LifecycleNode has no public accessor
        (test_lifecycle_state checks it against the node's get_state service).
        """
        return self._label

    def autostart(self) -> bool:
        """ros.autostart: configure and activate now. False if a transition failed."""
        if not self.cfg.ros.autostart:
            self.get_logger().info("unconfigured: waiting for lifecycle transitions")
            return True
        return (self.trigger_configure() == SUCCESS and self.trigger_activate() == SUCCESS)
