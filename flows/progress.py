"""What a user sees while a long stage runs: a live line in the terminal, a progress artifact and log
lines in the Prefect UI.

`Progress(label, total)` reports one loop (the episodes of an evaluation or a recording, expert
demos, training steps). In the terminal: on a TTY one line rewritten in place (`\\r`) holding every
loop running in the process (the base and EMA stages run side by side), and a line of its own when a
loop ends; elsewhere (CI, a log file) a line when another 10 % is done or 30 s went by, at most one
every 10 s, and the last one: never a line per episode. Inside a Prefect flow or task run it also
owns a progress artifact of that run (created at once, its description naming the label, updated as
the loop goes) and sends the same lines to the run's log (the Logs tab); outside a run it does
nothing Prefect-related and never imports prefect.

`say(message)`: a line of its own (a stage started, finished), on the console (clearing and
redrawing the live line) and in the run's log when inside a flow or task run.

`StageProgress(label)` gives the reporters of one stage run (flows.stages hands the core calls its
callbacks); reporting is no part of any stage key: it changes what a user sees, never what a stage
computes.
"""

from __future__ import annotations

import shutil
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, TextIO

# A run log handler and the UI see INFO records; the CLI keeps the console at WARNING (flows/cli.py
# prefect_env), so a line reaches the terminal once, from here.
LOG_LEVEL = 20  # logging.INFO


def _in_run() -> bool:
    """True inside a Prefect flow or task run (without importing prefect: no run without it)."""
    if "prefect" not in sys.modules:
        return False
    try:
        from prefect.context import FlowRunContext, TaskRunContext

        return TaskRunContext.get() is not None or FlowRunContext.get() is not None
    except Exception:
        return False


def run_logger():
    """The current flow or task run's logger, or None outside a run."""
    if not _in_run():
        return None
    try:
        from prefect.logging import get_run_logger

        return get_run_logger()
    except Exception:
        return None


def _isatty(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class _Terminal:
    """The live line of one stream: the status of every running reporter on it, ' | '-separated."""

    def __init__(self, stream: TextIO):
        self.stream = stream
        self.live: list[Progress] = []
        self.shown = False  # a live line is on screen (not ended by a newline)

    def _clear(self) -> None:
        if self.shown:
            self.stream.write("\r\x1b[K")
            self.shown = False

    def draw(self) -> None:
        self._clear()
        if self.live:
            width = max(20, shutil.get_terminal_size((120, 20)).columns - 1)
            text = " | ".join(p.status() for p in self.live)
            self.stream.write(text if len(text) <= width else text[: width - 3] + "...")
            self.shown = True
        self.stream.flush()

    def line(self, text: str) -> None:
        """A line of its own above the live line."""
        self._clear()
        self.stream.write(text + "\n")
        if self.live:
            self.draw()
        else:
            self.stream.flush()


_LOCK = threading.RLock()
_TERMINALS: dict[int, _Terminal] = {}


def _terminal(stream: TextIO) -> _Terminal:
    t = _TERMINALS.get(id(stream))
    if t is None or t.stream is not stream:
        t = _TERMINALS[id(stream)] = _Terminal(stream)
    return t


def _stamp(text: str) -> str:
    return f"{time.strftime('%H:%M:%S')} {text}"


def say(message: str, stream: TextIO | None = None) -> None:
    """`message` as a line of its own on the console (stdout) and, inside a flow or task run, as an
    INFO record of the run's log."""
    with _LOCK:
        s = stream or sys.stdout
        if _isatty(s):
            _terminal(s).line(_stamp(message))
        else:
            s.write(_stamp(message) + "\n")
            s.flush()
    logger = run_logger()
    if logger is not None:
        try:
            logger.log(LOG_LEVEL, message)
        except Exception:
            pass


class Progress:
    """One loop's progress: `update(done, total, successes=..., loss=...)`, or the core functions'
    callbacks `episode(done, total, outcome)` (outcome: an EpisodeOutcome or a bool, success) and
    `step(step, total, loss)`. A loop that reaches its total gets its last line; one that goes on
    past it (the demo generator's next wave of episodes) comes back to the live line. `close()`
    ends it for good. Never raises into the loop."""

    fraction = 0.1  # not a TTY: a line when another 10 % is done ...
    max_interval = 30.0  # ... or this many seconds went by (with something new done) ...
    min_interval = 10.0  # ... but never more often than this (the last line excepted)
    draw_interval = 0.1  # TTY: at most this often a redraw
    artifact_interval = 2.0  # Prefect: at most this often an artifact update (and the last)
    clock = staticmethod(time.monotonic)

    def __init__(
        self,
        label: str,
        total: int | None = None,
        *,
        unit: str = "episodes",
        stream: TextIO | None = None,
        prefect: bool = True,
    ):
        self.label, self.total, self.unit = label, total, unit
        self.done, self.successes, self.lost, self.loss = 0, 0, 0, None
        self._stream = stream
        self.t0 = self.clock()
        self._line_at, self._line_done = self.t0, 0
        self._drawn_at = 0.0
        self._artifact_at = 0.0
        self.closed = False  # at its total (or closed)
        self._ended = False  # closed: no more updates
        self._logger = run_logger() if prefect else None
        self._artifact = None
        if self._logger is not None:
            self._artifact = self._prefect(self._create_artifact)
        with _LOCK:
            self.tty = _isatty(self.stream)
            if self.tty:
                _terminal(self.stream).live.append(self)

    @property
    def stream(self) -> TextIO:
        return self._stream or sys.stdout

    # --------------------------------------------------------------------- callbacks of the core
    def episode(self, done: int, total: int, outcome: Any) -> None:
        """evaluate / record_rollouts / generate_demos: after each episode."""
        success = outcome if isinstance(outcome, bool) else bool(getattr(outcome, "success", False))
        lost = bool(getattr(outcome, "lost", False))
        self.update(done, total, successes=self.successes + success, lost=self.lost + lost)

    def step(self, step: int, total: int, loss: float | None = None) -> None:
        """train: every `log_every` steps, with the mean loss since the last call."""
        self.update(step, total, loss=loss)

    # --------------------------------------------------------------------- reporting
    def status(self) -> str:
        total = "?" if self.total is None else self.total
        text = f"{self.label}: {self.done}/{total} {self.unit}"
        if self.unit != "steps" or self.successes:
            text += f", {self.successes} successes"
            if self.done:
                text += f" ({100 * self.successes / self.done:.0f}%)"
        if self.lost:
            text += f", {self.lost} lost"
        if self.loss is not None:
            text += f", loss {self.loss:.4f}"
        return text

    def update(
        self,
        done: int,
        total: int | None = None,
        *,
        successes: int | None = None,
        lost: int | None = None,
        loss: float | None = None,
    ) -> None:
        try:
            if self._ended or (self.closed and done <= self.done):
                return
            if self.closed:  # more than its total came after all: live again
                self.closed = False
                with _LOCK:
                    if self.tty:
                        _terminal(self.stream).live.append(self)
            self._update(done, total, successes, lost, loss)
        except Exception:  # reporting must never break the loop it watches
            pass

    def _update(self, done, total, successes, lost, loss) -> None:
        now = self.clock()
        self.done = done
        if total is not None:
            self.total = total
        if successes is not None:
            self.successes = successes
        if lost is not None:
            self.lost = lost
        if loss is not None:
            self.loss = loss
        if self.total is not None and done >= self.total:
            self._finish()
            return
        due = self._line_due(now)
        with _LOCK:
            if self.tty:  # the live line; a line of its own only at the end
                if now - self._drawn_at >= self.draw_interval:
                    self._drawn_at = now
                    _terminal(self.stream).draw()
            elif due:
                self._write_line(self.status())
        if due:
            if self._logger is not None:
                self._log(self.status())
            self._line_at, self._line_done = now, done
        if self._artifact is not None and now - self._artifact_at >= self.artifact_interval:
            self._artifact_at = now
            self._prefect(self._update_artifact)

    def _line_due(self, now: float) -> bool:
        since = now - self._line_at
        if since < self.min_interval or self.done <= self._line_done:
            return False
        step = self.fraction * (self.total or 0)
        return since >= self.max_interval or (step > 0 and self.done - self._line_done >= step)

    def _write_line(self, text: str) -> None:
        with _LOCK:
            if self.tty:
                _terminal(self.stream).line(_stamp(text))
            else:
                self.stream.write(_stamp(text) + "\n")
                self.stream.flush()

    def _log(self, text: str) -> None:
        try:
            self._logger.log(LOG_LEVEL, text)
        except Exception:
            pass

    def close(self) -> None:
        """End the loop's reporting (idempotent): its last line unless it had one already."""
        self._ended = True
        self._finish()

    def _finish(self) -> None:
        """The last line (the loop's count, its time), the artifact's last update; the live line
        no longer shows it."""
        if self.closed:
            return
        self.closed = True
        try:
            with _LOCK:
                if self.tty:
                    t = _terminal(self.stream)
                    if self in t.live:
                        t.live.remove(self)
            if self.done:  # a loop that never started (an error first) leaves no line
                text = f"{self.status()} in {self.clock() - self.t0:.0f} s"
                self._write_line(text)
                if self._logger is not None:
                    self._log(text)
            elif self.tty:
                with _LOCK:
                    _terminal(self.stream).draw()
            if self._artifact is not None:
                self._prefect(self._update_artifact)
        except Exception:
            pass

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --------------------------------------------------------------------- Prefect
    def _percent(self) -> float:
        return 100.0 * min(1.0, self.done / self.total) if self.total else 0.0

    def _create_artifact(self):
        from prefect.artifacts import create_progress_artifact

        return create_progress_artifact(progress=0.0, description=f"{self.label}: started")

    def _update_artifact(self):
        from prefect.artifacts import update_progress_artifact

        return update_progress_artifact(self._artifact, progress=self._percent(), description=self.status())

    def _prefect(self, call: Callable[[], Any]) -> Any:
        """A call to Prefect's API that must not stop the stage: on an error the artifact is
        dropped (and said so once in the run's log)."""
        try:
            return call()
        except Exception as e:
            self._artifact = None
            if self._logger is not None:
                self._log(f"{self.label}: progress artifact dropped ({type(e).__name__}: {e})")
            return None


class StageProgress:
    """The reporters of one stage run: `callback(unit, what)` gives a core call's progress hook
    (`Progress.step` for unit 'steps', else `Progress.episode`), labelled with the stage's label
    (and `what`, e.g. the evaluation's view); `close()` ends those still open (a stage that failed
    leaves no live line behind)."""

    def __init__(self, label: str, stream: TextIO | None = None):
        self.label = label
        self.stream = stream
        self.reporters: list[Progress] = []

    def callback(self, unit: str = "episodes", what: str = "") -> Callable[..., None]:
        p = Progress(f"{self.label} ({what})" if what else self.label, unit=unit, stream=self.stream)
        self.reporters.append(p)
        return p.step if unit == "steps" else p.episode

    def close(self) -> None:
        for p in self.reporters:
            p.close()
