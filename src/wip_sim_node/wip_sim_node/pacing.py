"""How the plant's run advances: lockstep on the PID's commands, realtime on the wall clock.

Both pace a wip_sim_node.runner.PlantRunner with start, pause and resume (the lifecycle's
activate and deactivate).
"""
from __future__ import annotations

import threading


class LockstepPacing:
    """Each period's samples go out, then the period waits for its command.

    A command that does not come within timeout_s (ros.command_timeout) is a timeout of the
    runner's (PlantRunner.timeout); tick() restarts the wait at each /clock. The timer is the
    node's (create_timer on clock, destroy_timer); node.done says the node has ended.
    """

    def __init__(self, runner, timeout_s: float, node, clock):
        self.runner, self.node = runner, node
        self.timer = node.create_timer(timeout_s, self.on_timeout, clock=clock)
        self.timer.cancel()

    def destroy(self) -> None:
        self.node.destroy_timer(self.timer)

    def start(self) -> None:
        self.timer.reset()
        self.runner.lockstep_start()

    def resume(self) -> None:
        self.timer.reset()
        self.runner.lockstep_resume()

    def pause(self) -> None:
        self.runner.waiting = False
        self.timer.cancel()

    def tick(self) -> None:
        self.timer.reset()

    def stop(self) -> None:
        self.timer.cancel()

    def on_timeout(self) -> None:
        if not self.node.done:
            self.runner.timeout()

    def end(self, end_run) -> None:
        """End the run now: the end was found in a callback of the node's."""
        end_run()


class RealtimePacing:
    """The realtime loop (PlantRunner.realtime_loop) in a thread of its own.

    The loop thread finds the end of the run; end() hands it to the executor's thread, which
    makes the transition, by resetting a cancelled timer of the node's (the events executor
    has no guard conditions).
    """

    def __init__(self, runner, node, clock):
        self.runner, self.node = runner, node
        self._stop = threading.Event()
        self._thread = None
        self._end_run = None
        self._handover = node.create_timer(1e-3, self._ended, clock=clock)
        self._handover.cancel()

    def end(self, end_run) -> None:
        self._end_run = end_run
        self._handover.reset()

    def _ended(self) -> None:
        self._handover.cancel()
        self._end_run()

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self.runner.realtime_loop, args=(self._stop,),
                                        name="plant-loop", daemon=True)
        self._thread.start()

    resume = start

    def pause(self) -> None:
        """Stop the loop; wait for it unless called from it (the end of the run)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(5.0)

    def tick(self) -> None:
        pass

    def destroy(self) -> None:
        self.node.destroy_timer(self._handover)

    def stop(self) -> None:
        """At the process's end: the loop thread (a daemon) stops at its next sample."""
        self._stop.set()


def pacing(mode: str, runner, timeout_s: float, node, clock):
    """Return the pacing of mode: LockstepPacing or RealtimePacing."""
    if mode == "lockstep":
        return LockstepPacing(runner, timeout_s, node, clock)
    return RealtimePacing(runner, node, clock)
