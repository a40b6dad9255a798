"""Progress on stderr, through tqdm: a bar for counted work, a note for the rest.

``QUIET = True`` (``--quiet``) silences both. When the stream is not a terminal (a
log file, CI) the bar prints plain lines, at most one per ``LOG_INTERVAL`` s.
"""

import sys
import time

from tqdm import tqdm

QUIET = False
LOG_INTERVAL = 30.0  # seconds between lines of a bar that is not on a terminal


def note(message: str, stream=None):
    """One line of progress (a phase starting: compiling, Newton, a branch point)."""
    if not QUIET:
        print(message, file=stream or sys.stderr, flush=True)


class _Lines:
    """A stream for tqdm that turns its carriage-return redraws into lines."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, text: str):
        text = text.replace("\r", "").strip()
        if text:
            self.stream.write(text + "\n")

    def flush(self):
        self.stream.flush()


class Progress:
    """``bar = Progress(total, unit="chunk", scale=..., label=...)``; ``bar.update(k,
    note="")`` after each unit of work (``k`` new units); ``bar.close()``.
    ``scale`` converts units to the rate's unit (e.g. initial conditions per chunk).
    Rate and ETA (:meth:`rate`, :meth:`eta`) count from the first update on once
    there are two (the first unit usually includes compiling), from the start
    before that; units ``done`` before (a resumed run) are not in the rate."""

    def __init__(self, total: int, unit: str = "it", label: str = "", done: int = 0,
                 scale: float = 1.0, rate_unit: str | None = None, stream=None):
        self.total, self.done, self.scale = total, done, scale
        self.rate_unit = rate_unit or f"{unit}/s"
        self.start, self.start_done, self.first = time.time(), done, None
        stream = stream or sys.stderr
        tty = bool(getattr(stream, "isatty", lambda: False)())
        self.bar = tqdm(total=total, initial=done, desc=label, unit=unit, file=stream if tty else _Lines(stream),
                        disable=QUIET, mininterval=0.2 if tty else LOG_INTERVAL, ascii=not tty, dynamic_ncols=tty,
                        bar_format="{desc} {bar:24} {n_fmt}/{total_fmt} " + unit + "s{postfix}",
                        postfix=self._text(""))

    def update(self, k: int = 1, note: str = ""):
        self.done += k
        if self.first is None:
            self.first = (time.time(), self.done)
        self._postfix(note, refresh=False)
        self.bar.update(k)

    def _window(self) -> tuple[float, int]:
        t0, d0 = self.start, self.start_done
        if self.first is not None and self.done > self.first[1]:
            t0, d0 = self.first
        return time.time() - t0, self.done - d0

    def rate(self) -> float:
        """Rate in ``rate_unit`` (0 before any new unit)."""
        dt, new = self._window()
        return new * self.scale / dt if dt > 0 and new > 0 else 0.0

    def eta(self) -> float:
        """Seconds left (NaN before any new unit)."""
        dt, new = self._window()
        return (self.total - self.done) * dt / new if new > 0 else float("nan")

    def _text(self, note: str) -> str:
        eta = self.eta()
        return (f"{self.rate():.3g} {self.rate_unit}, ETA {f'{eta:.0f} s' if eta == eta else '?'}"
                + (f"  {note}" if note else ""))

    def _postfix(self, note: str, refresh: bool = True):
        self.bar.set_postfix_str(self._text(note), refresh=refresh)

    def close(self):
        self.bar.close()
