"""Progress and user messages: the library reports them, the CLI decides how they show.

Library code opens a task per long stage and advances it::

    with progress.task("sweep clip.mp4", total=len(frames)) as t:
        for ...:
            t.advance()

and sends one-line notes with ``progress.message(text)``. Until a reporter is
installed with ``configure`` (the CLI does it), both do nothing: the library
prints nothing by itself. ``ConsoleReporter`` is the CLI's: rich bars when its
console is a terminal, else ``PlainReporter`` lines (stage, done/total, rate,
ETA) every ``interval_s`` seconds or ``step`` of the total, so logs, CI and
``nohup`` show progress too. This module imports nothing from rangebench.
"""

from __future__ import annotations

import sys
import threading
import time
from contextlib import contextmanager
from typing import IO, Callable, Iterator


class Task:
    """One stage's progress. The base class ignores everything (no reporter)."""

    def advance(self, n: int = 1) -> None:
        """``n`` more units done."""

    def skip(self, n: int) -> None:
        """``n`` units already done earlier (a resumed run): counted, not in the rate."""
        self.advance(n)

    def update(self, description: str | None = None, total: int | None = None) -> None:
        """A new description or total."""

    def close(self) -> None:
        """The stage ended (normally or not)."""


class Reporter:
    """Where tasks and messages go. The base class drops them. ``console``: a rich
    Console for live displays (the replay table), None when there is none."""

    console = None

    def start(self, description: str, total: int | None, unit: str) -> Task:
        return Task()

    def message(self, text: str) -> None:
        pass


_reporter: Reporter = Reporter()
_lock = threading.Lock()


def configure(reporter: Reporter | None) -> Reporter:
    """Install ``reporter`` (None: drop everything again); returns the previous one."""
    global _reporter
    with _lock:
        prev, _reporter = _reporter, reporter or Reporter()
    return prev


def current() -> Reporter:
    """The installed reporter."""
    return _reporter


def start(description: str, total: int | None, *, unit: str = "frames", enabled: bool = True) -> Task:
    """Open a progress task (call its ``close()`` when the stage ends); a no-op when not ``enabled``."""
    return _reporter.start(description, total, unit) if enabled else Task()


@contextmanager
def task(description: str, total: int | None, *, unit: str = "frames", enabled: bool = True) -> Iterator[Task]:
    """``start`` as a context manager: the task is closed on exit."""
    t = start(description, total, unit=unit, enabled=enabled)
    try:
        yield t
    finally:
        t.close()


def message(text: str) -> None:
    """A one-line note for the user (shown by the CLI, dropped by default)."""
    _reporter.message(text)


def format_duration(seconds: float) -> str:
    """``75.2`` -> ``"1m15s"``; ``4000`` -> ``"1h06m"``."""
    s = int(round(max(seconds, 0.0)))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"


# ----------------------------------------------------------------------------- plain lines


class _PlainTask(Task):
    def __init__(self, owner: "PlainReporter", description: str, total: int | None, unit: str):
        self.owner, self.description, self.total, self.unit = owner, description, total, unit
        self.done = self.skipped = 0
        self.t0 = self.t_last = owner.clock()
        self.frac_last = 0.0
        self.lock = threading.Lock()
        self.closed = False
        owner.write(self._line())

    def _rate(self, now: float) -> float | None:
        dt = now - self.t0
        return (self.done - self.skipped) / dt if dt > 0 and self.done > self.skipped else None

    def _line(self, final: bool = False) -> str:
        now = self.owner.clock()
        rate = self._rate(now)
        of = f"/{self.total}" if self.total else ""
        pct = f" ({100 * self.done / self.total:.0f}%)" if self.total else ""
        head = f"{self.description}: {'done ' if final else ''}{self.done}{of} {self.unit}{'' if final else pct}"
        if final:
            tail = f" in {format_duration(now - self.t0)}"
            return head + tail + (f" ({rate:.2f} {self.unit}/s)" if rate else "")
        parts = [head]
        if rate:
            parts.append(f"{rate:.2f} {self.unit}/s")
            if self.total:
                parts.append(f"ETA {format_duration((self.total - self.done) / rate)}")
        return ", ".join(parts)

    def _maybe_print(self) -> None:
        now = self.owner.clock()
        frac = self.done / self.total if self.total else 0.0
        if now - self.t_last >= self.owner.interval_s or (self.total and frac - self.frac_last >= self.owner.step):
            self.t_last, self.frac_last = now, frac
            self.owner.write(self._line())

    def advance(self, n: int = 1) -> None:
        with self.lock:
            self.done += n
            self._maybe_print()

    def skip(self, n: int) -> None:
        with self.lock:
            self.skipped += n
            self.done += n
            self._maybe_print()

    def update(self, description: str | None = None, total: int | None = None) -> None:
        with self.lock:
            self.description = description or self.description
            self.total = total if total is not None else self.total

    def close(self) -> None:
        with self.lock:
            if not self.closed:
                self.closed = True
                self.owner.write(self._line(final=True))


class PlainReporter(Reporter):
    """Plain progress lines on a stream (stderr by default): one when a stage starts,
    then every ``interval_s`` seconds or ``step`` (a fraction) of its total, and one at its end."""

    def __init__(self, stream: Callable[[], IO[str]] | None = None, *, interval_s: float = 10.0, step: float = 0.05,
                 clock: Callable[[], float] = time.monotonic):
        self.stream = stream or (lambda: sys.stderr)
        self.interval_s, self.step, self.clock = interval_s, step, clock

    def write(self, line: str) -> None:
        s = self.stream()
        s.write(line + "\n")
        s.flush()

    def start(self, description: str, total: int | None, unit: str) -> Task:
        return _PlainTask(self, description, total, unit)

    def message(self, text: str) -> None:
        self.write(text)


# ----------------------------------------------------------------------------- rich bars


class _RichTask(Task):
    def __init__(self, owner: "ConsoleReporter", description: str, total: int | None):
        self.owner = owner
        self.id = owner.bars().add_task(description, total=total)

    def advance(self, n: int = 1) -> None:
        self.owner.bars().advance(self.id, n)

    def update(self, description: str | None = None, total: int | None = None) -> None:
        kw = {k: v for k, v in (("description", description), ("total", total)) if v is not None}
        self.owner.bars().update(self.id, **kw)

    def close(self) -> None:
        if self.id is not None:
            self.owner.finished(self.id)
            self.id = None


class ConsoleReporter(Reporter):
    """The CLI's reporter on a rich ``Console`` (stderr): rich bars when the console is a
    terminal (all open tasks share one live display), plain lines when it is not."""

    def __init__(self, console, *, interval_s: float = 10.0, step: float = 0.05):
        self.console = console
        self.plain = PlainReporter(lambda: console.file, interval_s=interval_s, step=step)
        self._bars = None
        self._lock = threading.Lock()

    def bars(self):
        with self._lock:
            if self._bars is None:
                from rich.progress import (
                    BarColumn,
                    MofNCompleteColumn,
                    Progress,
                    TextColumn,
                    TimeElapsedColumn,
                    TimeRemainingColumn,
                )

                self._bars = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                                      TimeElapsedColumn(), TimeRemainingColumn(), console=self.console,
                                      transient=True)
                self._bars.start()
            return self._bars

    def finished(self, task_id) -> None:
        with self._lock:
            if self._bars is None:
                return
            self._bars.remove_task(task_id)
            if not self._bars.tasks:
                self._bars.stop()
                self._bars = None

    def start(self, description: str, total: int | None, unit: str) -> Task:
        if self.console.is_terminal:
            return _RichTask(self, description, total)
        return self.plain.start(description, total, unit)

    def message(self, text: str) -> None:
        self.console.print(text, highlight=False, markup=False, soft_wrap=True)
