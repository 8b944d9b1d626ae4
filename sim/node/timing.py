"""When the simulator node steps and publishes (ROS-free): pacing, realtime clock, schedules.

* :class:`LockstepPacer` -- lockstep never runs faster than ``lockstep_max_rtf`` x wall time:
  unpaced lockstep takes every free cycle; pacing at 1.0 leaves the CPU to the other nodes of
  a closed loop on a small machine and makes their wall-clock rates mean what they mean in
  simulated time.
* :class:`LockstepWatchdog` -- lockstep, before the first answer: a new torque publisher or
  joint-state subscriber (a controller coming up) cannot have seen the states published
  before it matched, so the state is sent again; and no answer within ``lockstep_timeout_s``
  of wall time is a timeout.
* :class:`RealtimeClock` -- realtime mode advances the physics to ``realtime_factor`` x wall
  time, at most ``max_catchup_steps`` per tick; a larger backlog is dropped (counted) and
  shows up as a real-time factor < 1.
* :class:`ClockSchedule`, :class:`StepSchedule`, :class:`FrameSchedule` -- the ``/clock``
  messages (at most ``clock_hz``), the ground truth (every n physics steps) and the camera
  frames (at the camera rate of simulated time, skipping ahead when behind).

Wall times [s] are ``time.perf_counter`` / ``time.monotonic`` readings the caller passes in;
simulated times [ns] and physics steps are the simulator's.
"""

from __future__ import annotations

__all__ = [
    "LockstepPacer",
    "LockstepWatchdog",
    "RealtimeClock",
    "ClockSchedule",
    "StepSchedule",
    "FrameSchedule",
]

#: Pacing: sleep only when simulated time is ahead by more than this [s] of wall time.
PACE_MIN_SLEEP_S = 1e-3
#: Pacing: behind by more than this [s] (a stall): re-anchor instead of racing to catch up.
PACE_REANCHOR_S = 0.1


class LockstepPacer:
    """How long to sleep so that simulated time stays at most ``max_rtf`` x wall time.

    The first call anchors (wall, simulated) time; later calls measure from the anchor.
    """

    def __init__(self, max_rtf: float) -> None:
        self.max_rtf = float(max_rtf)
        self._anchor: tuple[float, int] | None = None

    def delay(self, now: float, sim_ns: int) -> float:
        """Seconds to sleep at wall time ``now`` [s] with simulated time ``sim_ns`` [ns] (0: none)."""
        if self._anchor is None:
            self._anchor = (now, sim_ns)
            return 0.0
        wall0, sim0 = self._anchor
        ahead = (sim_ns - sim0) * 1e-9 / self.max_rtf - (now - wall0)
        if ahead > PACE_MIN_SLEEP_S:
            return ahead
        if ahead < -PACE_REANCHOR_S:
            self._anchor = (now, sim_ns)
        return 0.0


class LockstepWatchdog:
    """What the lockstep watchdog does on a tick: ``"republish"``, ``"timeout"`` or None."""

    def __init__(self) -> None:
        self._publishers_seen = 0
        self._subscribers_seen = 0

    def check(
        self, *, answers: int, publishers: int, subscribers: int, waited_s: float, timeout_s: float
    ) -> str | None:
        """``answers``: torque answers so far; ``publishers``/``subscribers``: matched torque
        publishers and joint-state subscribers now; ``waited_s``: wall time [s] since the state
        was published."""
        if answers == 0:
            new_peer = publishers > self._publishers_seen or subscribers > self._subscribers_seen
            self._publishers_seen, self._subscribers_seen = publishers, subscribers
            if new_peer and publishers > 0:
                return "republish"
        if waited_s < timeout_s:
            return None
        return "timeout"


class RealtimeClock:
    """Physics steps due at a wall time: ``realtime_factor * step_hz`` steps per wall second.

    Parameters
    ----------
    factor : float
        Simulated seconds per wall second.
    step_hz : float
        Physics rate [Hz].
    max_catchup : int
        Most steps per call of :meth:`steps_due`; the rest of a backlog is dropped
        (:attr:`dropped`) and the clock re-anchored.
    now : float
        Wall time [s] of physics step ``steps``.
    """

    def __init__(
        self, factor: float, step_hz: float, max_catchup: int, now: float, steps: int = 0
    ) -> None:
        self.factor = factor
        self.step_hz = step_hz
        self.max_catchup = max_catchup
        self.anchor_wall = now
        self.anchor_steps = steps
        self.dropped = 0

    def steps_due(self, now: float, steps: int) -> int:
        """Steps to take at wall time ``now`` [s] when the simulator has taken ``steps`` (>= 0)."""
        target = self.anchor_steps + int((now - self.anchor_wall) * self.factor * self.step_hz)
        n = target - steps
        if n <= 0:
            return 0
        if n > self.max_catchup:
            self.dropped += n - self.max_catchup
            n = self.max_catchup
            self.anchor_wall = now
            self.anchor_steps = steps + n
        return n

    def due_time(self, steps: int) -> float:
        """Wall time [s] at which the simulator is due to have taken ``steps`` steps."""
        return self.anchor_wall + (steps - self.anchor_steps) / (self.factor * self.step_hz)


class ClockSchedule:
    """``/clock`` at most every ``1 / hz`` of simulated time, on multiples of the period
    (``hz`` = 0: with every state)."""

    def __init__(self, hz: float) -> None:
        self.period_ns = int(round(1e9 / hz)) if hz > 0 else 0
        self.next_ns = 0

    def due(self, t_ns: int, force: bool = False) -> bool:
        """True if a clock message goes out at ``t_ns`` (then the next one is scheduled)."""
        if not (force or t_ns >= self.next_ns):
            return False
        if self.period_ns:
            self.next_ns = (t_ns // self.period_ns + 1) * self.period_ns
        return True


class StepSchedule:
    """Something published every ``round(step_hz / hz)`` physics steps (``hz`` = 0: never on
    its own)."""

    def __init__(self, hz: float, step_hz: float) -> None:
        self.every = max(1, int(round(step_hz / hz))) if hz > 0 else 0
        self.next_step = 0

    def due(self, steps: int) -> bool:
        """True if it is due after ``steps`` physics steps."""
        return bool(self.every) and steps >= self.next_step

    def published(self, steps: int) -> None:
        """It was published after ``steps`` steps (also when not due): the next is ``every`` on."""
        if self.every:
            self.next_step = steps + self.every


class FrameSchedule:
    """Camera frames every ``period_ns`` of simulated time; when behind (e.g. a large control
    decimation), the next frame is one period after now instead of a burst of late ones."""

    def __init__(self, period_ns: int) -> None:
        self.period_ns = period_ns
        self.next_ns = 0

    def due(self, t_ns: int) -> bool:
        """True if a frame is due at ``t_ns`` (then the next one is scheduled)."""
        if t_ns < self.next_ns:
            return False
        self.next_ns += self.period_ns
        if self.next_ns <= t_ns:
            self.next_ns = t_ns + self.period_ns
        return True
