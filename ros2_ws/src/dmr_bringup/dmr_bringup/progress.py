"""Progress of a batch of runs: a redrawn bar on a terminal, a plain line every ~10 % elsewhere
(CI logs, `| tee`, notebooks), where carriage returns would pile up on one line."""

from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, total: int, unit: str = "runs", stream=None, steps: int = 10):
        self.total, self.unit, self.steps = total, unit, steps
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty()
        self.start = time.perf_counter()
        self._reported = 0  # plain mode: the last tenth printed

    def update(self, done: int):
        elapsed = time.perf_counter() - self.start
        if self.tty:
            bar = int(30 * done / self.total)
            self.stream.write(f"\r[{'#' * bar}{'.' * (30 - bar)}] {done}/{self.total} {self.unit}, {elapsed:5.0f} s")
            self.stream.flush()
            return
        step = done * self.steps // self.total
        if step > self._reported:
            self._reported = step
            self.stream.write(f"{done}/{self.total} {self.unit} ({100 * done // self.total} %), {elapsed:.0f} s\n")
            self.stream.flush()

    def close(self):
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
