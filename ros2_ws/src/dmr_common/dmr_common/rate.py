"""RateSchedule: a stamped stream taken down to at most `rate_hz`, on a schedule. Plain Python.

A mocap at 100 Hz (or the simulator's truth) read at 10 Hz by vicon_sim, or poses into the
estimator's `rate_hz`: the first stamp from each due time on is taken, and the next is due a
period after the previous *due time*, not after the stamp taken. Timing a period from the stamp
taken loses a frame whenever one comes a little early: stamps that jitter by a millisecond around
a 10 ms grid gave 9.2 Hz instead of 10 in real time (a frame 1 ms early waited for the next), and
poses at 10 Hz with jitter into a 10 Hz limit were taken every other one. A quarter of a period
of tolerance keeps an early frame: the mocap's own picks from a 100 Hz truth may come up to
its tolerance plus the truth's jitter early on the estimator's schedule (with a twentieth of a
period, the estimator skipped 1 of 414 poses in a real-time run; none with a quarter). A stamp
more than two periods before the schedule (time went back: a replay started over) starts it
again there.
"""

from __future__ import annotations

import math

TOLERANCE = 0.25  # of a period: how early a stamp may come and still be the one due


class RateSchedule:
    def __init__(self, rate_hz: float):
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
        self.period = 1.0 / rate_hz
        self.due = -math.inf

    def take(self, t: float) -> bool:
        """Whether the stamp t (s) is one to take; taking it moves the schedule on."""
        if self.due - t > 2 * self.period:
            self.due = -math.inf  # time went back
        if t < self.due - TOLERANCE * self.period:
            return False
        # a period after the due time; after a gap longer than a period, a period after t
        self.due = self.due + self.period if t < self.due + self.period else t + self.period
        return True
