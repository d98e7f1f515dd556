"""StampSync: the inputs of one step, matched by header stamp. Plain Python (no rclpy).

A step is triggered by one input (the estimator's leader pose, the controller's velocity
estimate, the bridge's torque command). Each other input is wanted at the trigger's own stamp
(`same`) or at the stamp of the previous step (`previous`: the voltage applied since then).

exact=True (lockstep simulation): a step is released once every wanted input is in, so that a
run does not depend on the order messages arrive in. What is missing is released as None once
it can no longer come: that input has already delivered a newer stamp (topics deliver in
order), or `patience` newer triggers are waiting (10 by default: in lockstep at most one is ever
pending, and a lost message is seen by the first rule at once; a replay on a busy machine may
queue several triggers before a slower topic's message is served, which is no loss). Steps are
released in stamp order.

exact=False (real time): a step is released at once, with each input's newest value, or None
where that value is further than the input's timeout from the trigger's stamp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Step:
    stamp: float
    trigger: object
    inputs: dict  # name -> message, or None when it is missing


class StampSync:
    def __init__(self, trigger: str, same=(), previous=(), exact=False, timeouts=None, patience=10, keep=2.0):
        self.trigger_name = trigger
        self.same, self.previous = tuple(same), tuple(previous)
        self.exact, self.patience, self.keep = exact, patience, keep
        self.timeouts = dict(timeouts or {})
        self._triggers: dict[float, object] = {}
        self._inputs = {name: {} for name in (*self.same, *self.previous)}
        self._newest = dict.fromkeys(self._inputs, -math.inf)
        self.last_stamp = None  # of the last step released
        self.incomplete = 0  # steps released with a wanted input missing

    def add(self, name: str, stamp: float, value) -> list[Step]:
        """Store a message; returns the steps this releases, oldest first."""
        if name == self.trigger_name:
            self._triggers[stamp] = value
        else:
            self._inputs[name][stamp] = value
            self._newest[name] = max(self._newest[name], stamp)
        return self._release()

    def _wanted(self, t):
        yield from ((name, t) for name in self.same)
        yield from ((name, self.last_stamp) for name in self.previous)

    def _release(self) -> list[Step]:
        out = []
        while self._triggers:
            t = min(self._triggers)
            inputs = {}
            for name, at in self._wanted(t):
                inputs[name] = self._exact(name, at) if self.exact else self._newest_within(name, t)
            if self.exact:
                missing = [n for (n, at) in self._wanted(t) if at is not None and inputs[n] is None]
                lost = all(self._newest[n] > at for n, at in self._wanted(t) if n in missing)
                if missing and not lost and len(self._triggers) <= self.patience:
                    break  # the rest of this step's inputs are on their way
                self.incomplete += bool(missing)
            out.append(Step(t, self._triggers.pop(t), inputs))
            self.last_stamp = t
            self._prune(t)
        return out

    def _exact(self, name, at):
        return None if at is None else self._inputs[name].get(at)

    def _newest_within(self, name, t):
        table = self._inputs[name]
        if not table:
            return None
        s = max(table)
        timeout = self.timeouts.get(name)
        return table[s] if timeout is None or abs(t - s) <= timeout else None

    def _prune(self, t):
        for table in self._inputs.values():
            for s in [s for s in table if s < t - self.keep]:
                del table[s]
