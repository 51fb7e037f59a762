"""rangebench.progress: plain progress lines when stderr is not a terminal; silence by default."""

from __future__ import annotations

import io
import re

from rangebench import progress


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _plain(interval_s=10.0, step=0.05):
    buf, clock = io.StringIO(), _Clock()
    return progress.PlainReporter(lambda: buf, interval_s=interval_s, step=step, clock=clock), buf, clock


def test_nothing_is_printed_without_a_reporter(capsys):
    prev = progress.configure(None)
    try:
        with progress.task("sweep x.mp4", 10) as t:
            t.advance(10)
        progress.message("hello")
    finally:
        progress.configure(prev)
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""


def test_plain_lines_every_step_with_rate_and_eta():
    rep, buf, clock = _plain(interval_s=1e9, step=0.25)  # only the 25 % steps print
    prev = progress.configure(rep)
    try:
        with progress.task("place park", 100) as t:
            for _ in range(100):
                clock.t += 0.5  # 2 frames/s
                t.advance()
    finally:
        progress.configure(prev)
    lines = buf.getvalue().splitlines()
    assert lines[0] == "place park: 0/100 frames (0%)"
    assert len(lines) == 1 + 4 + 1  # start, 25/50/75/100 %, end
    assert lines[1] == "place park: 25/100 frames (25%), 2.00 frames/s, ETA 38s"
    assert lines[-1] == "place park: done 100/100 frames in 50s (2.00 frames/s)"


def test_plain_lines_every_interval_and_skips_not_in_rate():
    rep, buf, clock = _plain(interval_s=10.0, step=1.0)  # only the 10 s interval prints
    t = rep.start("sweep clip.mp4", 1000, "frames")
    t.skip(500)  # a resumed run: already done, not part of the rate
    for _ in range(60):
        clock.t += 1.0
        t.advance()
    t.close()
    lines = buf.getvalue().splitlines()
    assert len(lines) == 1 + 6 + 1
    m = re.match(r"sweep clip.mp4: 510/1000 frames \(51%\), (\S+) frames/s, ETA (\S+)$", lines[1])
    assert m and float(m.group(1)) == 1.0 and m.group(2) == "8m10s"


def test_durations():
    assert [progress.format_duration(s) for s in (0, 59.4, 75, 3600 + 6 * 60 + 5)] == ["0s", "59s", "1m15s", "1h06m"]
