"""The simulated plant as the plant node runs it.

Stepping, the torque hold, the command deadline and zeroing policy, the fall, the end of the
run and the trace. No ROS import: the node gives it an Outputs (message building and
publishing) and feeds it the commands and the lockstep timeouts; test/test_plant_runner.py runs
it alone.

realtime: ``realtime_loop`` paces itself on the wall clock in steps of one sensor sample
(1/ros.sensor_rate_hz, rounded to a whole number per control period) and holds the newest
command (zero-order hold); a period whose command did not arrive before the next period starts
is a deadline miss, and after ros.torque_zero_after without any command the torque is zeroed.
lockstep: one sample per control period; the period is advanced once its command arrived
(``command``) or the node's timer called ``timeout`` (the last command is held, counted, and
zeroed once ros.torque_zero_after of plant time has passed without a command). The lockstep
sequence is that of wip_core.harness.loop.closed_loop, so the trajectory is the headless one, bit
for bit.

Sensors (sensors.timing): 'synchronous' reads every sensor at each step (lockstep: at each
control instant); 'drivers' reads the gyro, the accelerometer and the encoder on
sensing.timing's schedule, each at its own instants and stamped with its own offset and jitter
(realtime: a sample goes out at the first step at or after its instant).
"""
from __future__ import annotations

import math
import threading
import time
from typing import Protocol

from wip_core import params
from wip_ros import wire
from wip_ros.wire import SiSample
from wip_core.dynamics.model import Plant, TrueSample
from wip_core.harness.loop import format_row
from wip_core.sensing.timing import Sampler, Schedule

from .sensing import SensorPath

SPIN_BEFORE_PERIOD_S = 1e-3   # 4 % of one core at the default 22.6 ms period
TRACE_COLUMNS = ("t", "A", "alpha", "alpha_dot", "beta", "beta_dot", "u", "contact")


class Outputs(Protocol):
    # stamp: lockstep, sim time in seconds (float); realtime, the wall clock in whole ns (int)
    def reading(self, r: SiSample, stamp, effort: float) -> None: ...  # one sample
    def true_state(self, s: TrueSample, stamp) -> None: ...  # the period's true state
    def clock_tick(self, t_s: float) -> None: ...                  # lockstep: /clock
    def end(self) -> None: ...                                     # the run is over
    def warn(self, message: str) -> None: ...                      # for the node's log


def sample_count(cfg: params.Config, mode: str) -> int:
    """Plant steps per control period: one in lockstep, the sensor rate's in realtime."""
    cfg = params.config(cfg)
    if mode != "realtime":
        return 1
    return max(1, round(cfg.dt * wire.Units.from_params(cfg).T * cfg.ros.sensor_rate_hz))


class PlantRunner:
    def __init__(self, cfg: params.Config, mode: str, out: Outputs, clock=time.monotonic,
                 wall_ns=time.time_ns, sleep=time.sleep):
        cfg = params.config(cfg)
        self.cfg, self.mode, self.out = cfg, mode, out
        self._clock, self._wall_ns, self._sleep = clock, wall_ns, sleep
        self.n_sub = sample_count(cfg, mode)
        sub_dt = cfg.dt / self.n_sub
        self.plant = Plant(cfg.updated({"dt": sub_dt, "h": min(cfg.h, sub_dt)})
                           if self.n_sub > 1 else cfg)
        self.sensors = SensorPath(cfg, sub_dt)
        self.T = self.sensors.units.T
        self.period_s = cfg.dt * self.T
        self.sample_s = self.period_s / self.n_sub
        self.periods = int(round(cfg.ros.duration / cfg.dt)) if cfg.ros.duration > 0 else -1
        schedule = Schedule(cfg)
        self.drivers = not schedule.synchronous
        self.sampler = Sampler(schedule, self.plant, self.sensors.read) if self.drivers else None
        self.zero_after = cfg.ros.torque_zero_after
        self._trace = None
        if cfg.ros.trace_csv:
            self._trace = open(cfg.ros.trace_csv, "w", encoding="utf-8")
            self._trace.write(",".join(TRACE_COLUMNS) + "\n")
        # counters
        self.deadline_misses = 0    # realtime: a period without a new command
        self.timeouts = 0           # lockstep: a period whose command did not come in time
        self.zeroed = 0             # periods in which the plant zeroed the torque itself
        self.commands = 0
        self.samples = 0
        self.skipped = 0            # realtime samples not published because the loop was late
        self.fallen = False
        self.fall_at = None         # {t, alpha, fall_limit} of the sample beyond fall_limit
        self.over = False
        # the newest command (written by the node's thread, read by the realtime loop)
        self._cmd_seq = 0
        self._cmd_u = 0.0
        self._cmd_time = None
        # lockstep
        self.waiting = False
        self._sample = None
        self._published_seq = 0
        self._last_cmd_plant_t = 0.0   # plant time (s) of the last command taken
        self._inside = []
        # realtime: the torque held over every step since the last sample went out (NaN: it
        # changed there), reported with the next sample as the wheel's effort; _stepped None:
        # no step since. Lockstep reports none: the command switches at the instant it
        # answers, which the observer knows exactly, while a driver's stamp offset can move
        # its sample across that instant.
        self._held = self.plant.u if mode == "realtime" else math.nan
        self._stepped = None
        # realtime: where a paused loop resumes
        self._rt_i = 0
        self._rt_next = None

    # -- commands ------------------------------------------------------------------------------
    def command(self, u: float) -> None:
        """Take a command, in model units, that the node accepted."""
        self.commands += 1
        self._cmd_u = u
        self._cmd_time = self._clock()
        self._cmd_seq += 1
        if self.mode == "lockstep" and self.waiting:
            self.waiting = False
            self._finish_period(u)

    # -- lockstep ------------------------------------------------------------------------------
    def lockstep_start(self) -> None:
        self._publish_period()

    def lockstep_resume(self) -> None:
        """After a pause: the period's command may have come meanwhile."""
        if self._cmd_seq != self._published_seq:
            self._finish_period(self._cmd_u)
        else:
            self.waiting = True

    def timeout(self) -> bool:
        """Handle a period whose command did not come in time: hold the last one.

        Zero it once ros.torque_zero_after of plant time has passed without one. False if not
        waiting.
        """
        if not self.waiting or self.over:
            return False
        self.waiting = False
        self.timeouts += 1
        self.out.warn(f"no command within {self.cfg.ros.command_timeout} s at "
                      f"t={self._sample.t:g}: holding the last one ({self.timeouts} timeouts)")
        u = self.plant.u
        if self._sample.t * self.T - self._last_cmd_plant_t > self.zero_after:
            u = 0.0
            self.zeroed += 1
        self._finish_period(u, timed_out=True)
        return True

    def _publish_period(self) -> None:
        s = self._sample = self.plant.sample()
        t_s = s.t * self.T
        self.out.clock_tick(t_s)
        self.waiting = True
        self._published_seq = self._cmd_seq
        # The period's samples in time order: those inside it (read while advancing), then
        # those at its instant.
        for stamp_s, r in self._inside + self.read_at(s):
            self._reading(r, stamp_s if self.drivers else t_s)
        self._inside = []
        self.out.true_state(s, t_s)

    def _finish_period(self, u: float, timed_out: bool = False) -> None:
        s = self._sample
        if not timed_out:
            self._last_cmd_plant_t = s.t * self.T
        self.trace(s, u)
        if self._ended(s):
            return
        self._inside = self.advance(u, (self.plant.periods + 1) * self.cfg.dt)
        self._publish_period()

    # -- realtime ------------------------------------------------------------------------------
    def realtime_loop(self, stop: threading.Event) -> None:
        """Run the realtime loop, paced on the wall clock.

        Sample i is computed (state, readings) right after sample i-1 is advanced, so at its
        instant only the publish is left; before a period's first sample the last
        SPIN_BEFORE_PERIOD_S are spun rather than slept (a sleep here overshoots by 0.15 ms
        typically, 0.9 ms at p99), since that sample is the one the control loop answers. A
        paused loop (stop set) resumes from its sample, stamped from the wall time it resumes.
        """
        clock = self._clock
        dts = self.sample_s
        i = self._rt_i
        t0 = clock() - i * dts
        wall0 = self._wall_ns() - int(round(i * dts * 1e9))
        seen = self._cmd_seq
        zeroing = False
        period_had_cmd = True
        if self._rt_next is None:
            s = self.plant.sample()
            self._rt_next = (s, self.read_at(s), [])   # inside: the drivers' samples of the step
        s, r, inside = self._rt_next
        while not stop.is_set():
            target = t0 + i * dts
            boundary = i % self.n_sub == 0
            lag = clock() - target
            if lag < 0:
                if boundary:
                    if lag < -SPIN_BEFORE_PERIOD_S:
                        self._sleep(-lag - SPIN_BEFORE_PERIOD_S)
                    while clock() < target:
                        pass
                else:
                    self._sleep(-lag)
                lag = 0.0
            # Whole nanoseconds: seconds since 1970 as a float keep only 0.24 us, a timing noise
            # the observer would read as motion of channels it takes as exact.
            stamp = wall0 + int(round(i * dts * 1e9))
            if self.drivers:
                # A driver's sample is never skipped: it goes out late, with its own stamp.
                for st, rd in inside + r:
                    self._reading(rd, wall0 + int(round(st * 1e9)))
            elif lag > dts and not boundary:
                # Late by more than a sample: integrate to catch up, publish only the period
                # samples (the control loop needs every one of those).
                self.skipped += 1
            else:
                self._reading(r[0][1], stamp)
            # A command that came while the sensors went out still counts for the period
            # before; one that comes while the true state and the markers go out (drawing them
            # takes longer than the loop's latency) may already answer this sample, so it
            # counts for the period this sample starts.
            arrived = self._cmd_seq
            if boundary:
                self.out.true_state(s, stamp)
            if arrived != seen:
                seen = arrived
                period_had_cmd = True
            if boundary and i > 0:
                if not period_had_cmd:
                    self.deadline_misses += 1
                period_had_cmd = False
            u = self._cmd_u
            if self._cmd_time is not None and clock() - self._cmd_time > self.zero_after:
                u = 0.0
                if not zeroing:
                    zeroing = True
                    self.zeroed += 1
                    self.out.warn(f"no command for {self.zero_after} s: zero torque")
            else:
                zeroing = False
            # A fall between period boundaries gets its own row, so the trace shows it.
            fallen = self.plant.fallen()
            if boundary or fallen:
                self.trace(s, u)
            if fallen or (self.periods >= 0 and i >= self.periods * self.n_sub):
                self._ended(s)
                return
            inside = self.advance(u, (i + 1) * self.plant.dt)
            i += 1
            s = self.plant.sample()
            r = self.read_at(s)
            self._rt_i, self._rt_next = i, (s, r, inside)

    # -- the plant and its sensors -------------------------------------------------------------
    def advance(self, u: float, t_end: float) -> list:
        """Advance one plant step holding u: [(stamp s, reading)] of the drivers inside it."""
        if self.mode == "realtime":
            self._stepped = u if self._stepped is None or self._stepped == u else math.nan
            self._held = self._stepped
        if self.sampler is None:
            self.plant.advance(u)
            return []
        return [(smp.stamp * self.T, r) for smp, r in self.sampler.advance(u, t_end)]

    def read_at(self, s) -> list:
        """Return the readings at sample s: all sensors (synchronous) or the drivers due at s.t."""
        if self.sampler is None:
            return [(s.t * self.T, self.sensors.read(s))]
        return [(smp.stamp * self.T, r) for smp, r in self.sampler.at(s)]

    def _reading(self, r: SiSample, stamp) -> None:
        self.out.reading(r, stamp, self._held)
        self._stepped = None
        self.samples += 1

    def trace(self, s, u: float) -> None:
        if self._trace:
            self._trace.write(format_row((s.t, s.A, s.alpha, s.alpha_dot, s.beta, s.beta_dot,
                                          u, s.contact)) + "\n")

    def _ended(self, s) -> bool:
        if self.plant.fallen():
            self.fallen = True
            self.fall_at = {"t": s.t, "alpha": s.alpha, "fall_limit": self.cfg.fall_limit}
        elif not (self.periods >= 0 and self.plant.periods >= self.periods * self.n_sub):
            return False
        self.over = True
        self.out.end()
        return True

    def describe(self) -> str:
        return (f"mode={self.mode} period={self.period_s * 1e3:.3f} ms "
                f"samples/period={self.n_sub} (sensor rate {1.0 / self.sample_s:.1f} Hz) "
                f"T={self.T:.6g} s sensors={self.cfg.sensors.model}")

    def close(self) -> None:
        if self._trace:
            self._trace.close()
            self._trace = None

    def stats(self) -> dict:
        y = self.plant.y
        periods = self.plant.periods // self.n_sub
        return {"periods": periods, "t": self.plant.t, "samples": self.samples,
                "skipped_samples": self.skipped, "commands": self.commands,
                "deadline_misses": self.deadline_misses, "timeouts": self.timeouts,
                "zeroed": self.zeroed, "fallen": self.fallen, "fall": self.fall_at,
                "final": {"A": y[0], "alpha": y[1], "alpha_dot": y[2], "beta": y[3],
                          "beta_dot": y[4], "contact": self.plant.mode}}


def fall_message(fall: dict) -> str:
    return (f"|alpha| = {abs(fall['alpha']):.3g} rad > fall_limit {fall['fall_limit']} at "
            f"t = {fall['t']:g}")
