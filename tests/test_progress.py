"""The progress bar's rate and ETA."""

import io

from jaxwalk import progress
from jaxwalk.progress import Progress


def test_eta_excludes_the_first_unit_which_includes_compiling(monkeypatch):
    now = [0.0]
    monkeypatch.setattr(progress.time, "time", lambda: now[0])
    out = io.StringIO()
    bar = Progress(10, unit="chunk", scale=100, rate_unit="IC/s", stream=out)
    now[0] = 60.0  # first chunk: 50 s of compiling + 10 s of work
    bar.update()
    assert "ETA   540s" in out.getvalue().split("\r")[-1]  # only one unit seen: 60 s each
    now[0] = 70.0  # then 10 s per chunk
    bar.update()
    now[0] = 80.0
    bar.update()
    last = out.getvalue().split("\r")[-1]
    assert "3/10 chunks" in last and "ETA    70s" in last and " 10 IC/s" in last


def test_a_resumed_bar_counts_only_new_units_in_its_rate(monkeypatch):
    now = [0.0]
    monkeypatch.setattr(progress.time, "time", lambda: now[0])
    out = io.StringIO()
    bar = Progress(4, unit="chunk", done=2, stream=out)
    now[0] = 5.0
    bar.update()
    last = out.getvalue().split("\r")[-1]
    assert "3/4 chunks" in last and "ETA     5s" in last
