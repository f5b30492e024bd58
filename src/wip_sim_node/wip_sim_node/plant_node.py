"""wip-plant: the simulated WIP as a ROS 2 node over wip_sim_node.runner.PlantRunner.

The runner (ROS-free) does the stepping, the torque hold, the deadline and zeroing policy, the
fall and the trace; wip_sim_node.topics turns its readings into messages, .commands takes the
torque, .pacing runs it (lockstep, or realtime in a thread), .status holds the start-up,
command and diagnostics rules (ROS-free).

Managed (wip_ros.managed): activation starts the run once the observer and the PID are
connected; deactivation pauses it (the physics stops with the sensors) and activation resumes
it. At the end of the run (duration, or a fall) the plant deactivates itself, so a manager
(wip-bringup) sees the end on the standard transition_event topic.
"""
from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType

from wip_ros import wire
from wip_core.compiled.precompile import warm
from wip_ros import contract
from wip_ros import convert
from wip_ros.commander import CommandGuard, qualify
from wip_ros.managed import ManagedNode
from wip_ros.matching import graph_counts, unmatched
from wip_ros import ros_params
from wip_ros.node_params import declare
from wip_ros.runtime import Throttled, Usage, run

from .commands import CommandInput
from .pacing import pacing
from .runner import PlantRunner, fall_message
from .status import RunClock, StartupWait, diagnostics, run_stats, waiting_for
from .topics import PlantTopics


class PlantNode(ManagedNode):
    role = "plant"

    def __init__(self):
        super().__init__("wip_plant")
        cfg = self.cfg = ros_params.typed(declare(self, self.role))
        self.mode = cfg.ros.mode
        if self.mode == "realtime":
            # The sample loop runs in its own thread, beside the executor's (the C++ events
            # executor: it releases the GIL while it waits). A short switch interval hands the
            # GIL to the woken loop thread promptly.
            sys.setswitchinterval(2e-4)
        self.units = wire.Units.from_params(cfg)
        self.guard = CommandGuard(qualify(cfg.ros.controller, self.get_namespace()))
        self.rejects = Throttled(self.get_logger())
        self.usage = Usage()
        self.pub_diag = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(cfg.ros.diagnostics_period, self.publish_diagnostics,
                          clock=self._steady)
        self.runner = self.topics = self.pacing = self._startup = self._startup_wait = None
        self.run_clock = RunClock()
        self.startup_failed = False

    def configure(self) -> None:
        from wip_core.harness.loop import warm_up     # the loop's code, loaded when configured
        cfg = self.cfg
        warm(lambda: warm_up(cfg.updated({"observer.method": "exact"})), " for the plant",
             self.get_logger().info)
        self.topics = PlantTopics(self, cfg, self.mode, lambda: self.pacing.tick(), self.end,
                                  self.get_logger().warning)
        self.commands = CommandInput(self, self.guard, self.mode, self.units,
                                     cfg.torque_limit, self.rejects, self._steady,
                                     self.publish_diagnostics, self.on_command)
        self.runner = PlantRunner(cfg, self.mode, self.topics)
        self.pacing = pacing(self.mode, self.runner, cfg.ros.command_timeout, self,
                             self._steady)
        self.get_logger().info(f"{self.runner.describe()} torque from "
                               f"{self.guard.controller or 'any publisher'}")

    def activate(self) -> None:
        if self.run_clock.started is None:
            self._startup = self.create_timer(0.05, self.check_peers, clock=self._steady)
            self._startup_wait = StartupWait(self.cfg.ros.startup_timeout)
            return
        self.run_clock.resume()
        self.get_logger().info("resumed")
        self.pacing.resume()

    def deactivate(self) -> None:
        if self._startup is not None:
            self.destroy_timer(self._startup)
            self._startup = None
        if not self.run_clock.running:
            return
        self.run_clock.pause()
        self.pacing.pause()
        self.get_logger().info("paused (deactivated)")

    def cleanup(self) -> None:
        self.topics.destroy()
        self.commands.destroy()
        self.pacing.destroy()
        self.runner.close()

    # -- start-up: wait until the observer and the PID are connected (status.waiting_for) ----
    def check_peers(self) -> None:
        self.commands.watch.check()
        missing = waiting_for(self.topics.peers(self.guard, self.commands.sub),
                              self.cfg.ros.recorders, self.cfg.observer.method == "exact")
        if missing is None and self.mode == "lockstep":
            missing = unmatched(graph_counts(self, self.topics.all()))
        error = self._startup_wait.check(missing)
        if missing is not None and error is None:
            return
        self.destroy_timer(self._startup)
        self._startup = None
        if error is not None:
            self.get_logger().error(error)
            self.startup_failed = True
            self.done = True
            return
        time.sleep(0.3)     # endpoint matching trails graph discovery a little
        self.start()

    def start(self) -> None:
        self.run_clock.start()
        self.usage.active()
        self.get_logger().info("peers connected; running")
        self.pacing.start()

    def on_command(self, tau: float, u: float) -> None:
        self.topics.command = (tau, u)
        self.runner.command(u)

    # -- end of run ----------------------------------------------------------------------------
    def end(self) -> None:
        r = self.runner
        if r.fallen:
            self.get_logger().error(f"pendulum fell: {fall_message(r.fall_at)}; ending the run")
        self.run_clock.finish()
        self.usage.stop()
        self.pacing.end(self.end_run)

    def end_run(self) -> None:
        """End the run: deactivate, then see the last messages delivered.

        A manager sees the deactivation on transition_event and stops the observer and the PID
        before their watchdogs take the silence for a fault.
        """
        if self.state == "active":
            self.trigger_deactivate()
        self.publish_diagnostics()
        # The last samples and the final status (ERROR on a fall) must reach every reliable
        # reader before the process goes: a recorder that is behind could otherwise lose them
        # with the writer.
        self.topics.flush(2.0, extra=[self.pub_diag])
        self.done = True

    def finish(self) -> None:
        self.run_clock.finish()
        if self.runner is not None:
            self.pacing.stop()
            self.runner.close()

    def exit_code(self) -> int:
        fallen = self.runner is not None and self.runner.fallen
        return 1 if fallen or self.startup_failed else 0

    # -- reporting -----------------------------------------------------------------------------
    def stats(self) -> dict:
        return run_stats(self.runner, self.run_clock, self.mode, self.rejects)

    def summary(self) -> dict:
        level, message, values = self.guard.status()
        return {**self.stats(), "command_level": level, "command_status": message,
                "command": values}

    def publish_diagnostics(self) -> None:
        level, msg, values = diagnostics(self.stats(), self.runner is not None,
                                         self.guard.status(), self.state,
                                         self.run_clock.finished is not None)
        try:
            self.pub_diag.publish(convert.diagnostics_msg(
                time.time(), "wip_plant: loop", level, msg, convert.flat_values(values)))
        except Exception:  # the context may already be shut down at the very end
            pass


def main(argv=None) -> int:
    return run(PlantNode, "wip-plant", argv)


if __name__ == "__main__":
    raise SystemExit(main())
