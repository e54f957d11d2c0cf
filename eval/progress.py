"""Progress output that reads well in a terminal and in a log file.

On a terminal the stages show tqdm's bars. When stderr is not a terminal (``p3p run > log 2>&1``,
CI), :class:`LineProgressStream` turns the bars' carriage-return redraws into plain lines: one
per stage at most every 10 % of its total, and one at its end; text that is not a progress bar
passes through unchanged. ``p3p`` wraps stderr in it for every command (:func:`lines_when_piped`),
so the bars of every stage, whichever module draws them, obey it.
"""

from __future__ import annotations

import contextlib
import re
import sys

_PERCENT = re.compile(r"(\d+)%\|")
_BAR = re.compile(r"\s*\|[^|]*\|\s*")


def _tidy(status: str) -> str:
    """A tqdm status line without its bar graphic: ``log: 40% 114/284 [00:01<00:02, ...]``."""
    return _BAR.sub(" ", status.strip(), count=1)


class LineProgressStream:
    """A text stream over ``stream`` that writes progress bars as lines (see the module)."""

    def __init__(self, stream, step_percent: int = 10):
        self._stream = stream
        self._step = int(step_percent)
        self._current = ""          # text since the last carriage return or newline
        self._in_bar = False        # a carriage return came since the last newline
        self._shown: dict[str, int] = {}   # per stage: the last step written
        self._last_line = None

    # -- what tqdm and print call --------------------------------------------------------------
    def write(self, s: str) -> int:
        for piece in re.split(r"(\r|\n)", s):
            if piece == "\r":
                if self._current.strip():
                    self._redraw(self._current)
                self._current, self._in_bar = "", True
            elif piece == "\n":
                if self._in_bar:
                    if self._current.strip():
                        self._finish(self._current)
                else:
                    self._stream.write(self._current + "\n")
                self._current, self._in_bar = "", False
            else:
                self._current += piece
        return len(s)

    def flush(self) -> None:
        if self._current and not self._in_bar:
            self._stream.write(self._current)
            self._current = ""
        self._stream.flush()

    def isatty(self) -> bool:
        return False

    def __getattr__(self, name):        # encoding, fileno, ... of the stream underneath
        return getattr(self._stream, name)

    # -- progress lines --------------------------------------------------------------------------
    def _stage(self, status: str) -> str:
        return status.strip().split(":", 1)[0]

    def _emit(self, line: str) -> None:
        if line != self._last_line:
            self._stream.write(line + "\n")
            self._stream.flush()
            self._last_line = line

    def _redraw(self, status: str) -> None:
        m = _PERCENT.search(status)
        if m is None:                   # no total: only the end is written
            return
        stage, step = self._stage(status), int(m.group(1)) // self._step
        if 0 < step < 100 // self._step and step > self._shown.get(stage, 0):
            self._shown[stage] = step
            self._emit(_tidy(status))

    def _finish(self, status: str) -> None:
        self._shown.pop(self._stage(status), None)
        self._emit(_tidy(status))


@contextlib.contextmanager
def lines_when_piped():
    """Within the block, sys.stderr writes progress bars as lines when it is not a terminal."""
    original = sys.stderr
    if isinstance(original, LineProgressStream) or _isatty(original):
        yield
        return
    sys.stderr = LineProgressStream(original)
    try:
        yield
    finally:
        sys.stderr.flush()
        sys.stderr = original


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class _NoBar:
    def update(self, n: int = 1) -> None:
        pass


@contextlib.contextmanager
def progress_bar(total: int, desc: str, unit: str, enabled: bool = True):
    """A tqdm bar over ``total`` items on stderr (as lines when stderr is not a terminal), or
    nothing when not ``enabled``; yields an object with ``update(n)``."""
    if not enabled:
        yield _NoBar()
        return
    from tqdm import tqdm

    stream = sys.stderr if _isatty(sys.stderr) or isinstance(sys.stderr, LineProgressStream) \
        else LineProgressStream(sys.stderr)
    bar = tqdm(total=total, desc=desc, unit=unit, file=stream, dynamic_ncols=True)
    try:
        yield bar
    finally:
        bar.close()
        stream.flush()
