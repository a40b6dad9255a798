"""The progress bar's rate and ETA, and its output off a terminal."""

import io

from jaxwalk import progress
from jaxwalk.progress import Progress


def test_eta_excludes_the_first_unit_which_includes_compiling(monkeypatch):
    now = [0.0]
    monkeypatch.setattr(progress.time, "time", lambda: now[0])
    bar = Progress(10, unit="chunk", scale=100, rate_unit="IC/s", stream=io.StringIO())
    now[0] = 60.0  # first chunk: 50 s of compiling + 10 s of work
    bar.update()
    assert bar.eta() == 540.0  # only one unit seen: 60 s each
    now[0] = 70.0  # then 10 s per chunk
    bar.update()
    now[0] = 80.0
    bar.update()
    assert bar.eta() == 70.0 and bar.rate() == 10.0


def test_a_resumed_bar_counts_only_new_units_in_its_rate(monkeypatch):
    now = [0.0]
    monkeypatch.setattr(progress.time, "time", lambda: now[0])
    bar = Progress(4, unit="chunk", done=2, stream=io.StringIO())
    now[0] = 5.0
    bar.update()
    assert bar.eta() == 5.0 and bar.rate() == 0.2


def test_off_a_terminal_the_bar_writes_plain_lines_with_rate_and_eta(monkeypatch):
    monkeypatch.setattr(progress, "LOG_INTERVAL", 0.0)
    out = io.StringIO()
    bar = Progress(3, unit="chunk", label="basin", stream=out)
    for _ in range(3):
        bar.update()
    bar.close()
    text = out.getvalue()
    assert "\r" not in text and "3/3 chunks" in text.splitlines()[-1] and "ETA" in text


def test_quiet_writes_nothing(monkeypatch):
    monkeypatch.setattr(progress, "QUIET", True)
    out = io.StringIO()
    bar = Progress(2, stream=out)
    bar.update()
    bar.close()
    progress.note("compiling ...", stream=out)
    assert out.getvalue() == ""
