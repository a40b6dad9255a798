"""A one-line progress bar on stderr: done/total, rate, ETA (no dependency)."""

import sys
import time


class Progress:
    """``bar = Progress(total, unit="chunk", scale=..., label=...)``; ``bar.update(k,
    note="")`` after each unit of work (``k`` new units); ``bar.close()``.
    ``scale`` converts units to the rate's unit (e.g. initial conditions per chunk).
    Rate and ETA are measured from the first update on once there are two (the
    first unit usually includes compiling), from the start before that."""

    def __init__(self, total: int, unit: str = "it", label: str = "", done: int = 0,
                 scale: float = 1.0, rate_unit: str | None = None, stream=None, width: int = 24):
        self.total, self.unit, self.label, self.done = total, unit, label, done
        self.scale, self.rate_unit = scale, rate_unit or f"{unit}/s"
        self.stream = stream or sys.stderr
        self.width, self.start, self.start_done = width, time.time(), done
        self.first = None  # (time, done) at the first update
        self._draw("")

    def update(self, k: int = 1, note: str = ""):
        self.done += k
        if self.first is None:
            self.first = (time.time(), self.done)
        self._draw(note)

    def _draw(self, note: str):
        frac = self.done / self.total if self.total else 1.0
        fill = int(round(self.width * frac))
        t0, d0 = (self.start, self.start_done)
        if self.first is not None and self.done > self.first[1]:
            t0, d0 = self.first
        dt, new = time.time() - t0, self.done - d0
        rate = new * self.scale / dt if dt > 0 and new > 0 else 0.0
        eta = (self.total - self.done) * dt / new if new > 0 else float("nan")
        eta_s = f"{eta:5.0f}s" if eta == eta else "    ?"
        line = (f"\r{self.label} [{'#' * fill}{'.' * (self.width - fill)}] {self.done}/{self.total} "
                f"{self.unit}s  {rate:8.3g} {self.rate_unit}  ETA {eta_s} {note}")
        self.stream.write(line[:160].ljust(100))
        self.stream.flush()

    def close(self):
        self.stream.write("\n")
        self.stream.flush()
