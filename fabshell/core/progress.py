"""Progress lines for long steps: on stderr when it is a terminal, and in a log.

A :class:`Progress` is a callable taking one status line.  Stages accept
any ``callable(str)`` (or None) so that kernels stay free of I/O; the CLI
passes a :class:`Progress`.  On a terminal, lines overwrite each other
(``\\r``) until a stage ends (:meth:`done`); with ``--quiet`` or when stderr
is not a terminal nothing is printed.  Every line also goes to the log (a
list kept in memory, written into the package as ``fabshell.log``).
"""

from __future__ import annotations

import re
import sys
import time

_last_line: list[str] = []  # the latest line of any Progress, for an error's context


def last_stage() -> str | None:
    """The latest progress line (without numbers' detail), or None: where a run was."""
    return _last_line[0] if _last_line else None


class Progress:
    def __init__(
        self,
        enabled: bool | None = None,
        stream=None,
        min_interval_s: float = 0.1,
        log_interval_s: float = 0.25,
    ):
        self.stream = stream if stream is not None else sys.stderr
        if enabled is None:
            enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.enabled = enabled
        self.min_interval_s = min_interval_s
        self.t0 = time.perf_counter()
        self.log_interval_s = log_interval_s
        self._last = 0.0
        self._last_log = -float("inf")
        self._last_kind = None
        self._width = 0
        self.log: list[str] = []

    def _stamp(self) -> str:
        return f"[{time.perf_counter() - self.t0:7.1f} s]"

    def __call__(self, message: str) -> None:
        now = time.perf_counter()
        # iteration lines are many: the log keeps one per log_interval_s of each kind
        # (a kind is the text before the first digit, a bracketed clock such as the
        # search's "[14 s of 120 s, ...]" left out, so that "k search: trying" is a
        # kind of its own on a machine of any speed); a new kind is always logged
        kind = re.split(r"\d", re.sub(r"\[[^\]]*\]", "", message), maxsplit=1)[0]
        _last_line[:] = [message]
        if kind != self._last_kind or now - self._last_log >= self.log_interval_s:
            self.log.append(f"{self._stamp()} {message}")
            self._last_log = now
            self._last_kind = kind
        if not self.enabled:
            return
        if now - self._last < self.min_interval_s:
            return
        self._last = now
        line = f"{self._stamp()} {message}"
        pad = max(self._width - len(line), 0)
        self.stream.write("\r" + line + " " * pad)
        self.stream.flush()
        self._width = len(line)

    def done(self, message: str) -> None:
        """End a stage with a line that stays."""
        _last_line[:] = [message]
        self.log.append(f"{self._stamp()} {message}")
        if not self.enabled:
            return
        line = f"{self._stamp()} {message}"
        pad = max(self._width - len(line), 0)
        self.stream.write("\r" + line + " " * pad + "\n")
        self.stream.flush()
        self._width = 0
        self._last = 0.0

    def text(self) -> str:
        return "\n".join(self.log) + "\n"


def call(progress, message: str) -> None:
    """Call ``progress(message)`` if a progress callable was given."""
    if progress is not None:
        progress(message)


def with_budget(progress, t0: float, budget_s: float, attempts=None, read=lambda: 0):
    """``progress`` with the search's budget in every ``"k search: ..."`` line:
    ``"k search [14 s of 120 s, 106 s left]: ..."`` (and ``"attempt 230 of 2000"``
    when the budget is in attempts); None stays None.  ``t0``: when the budget
    began (``time.perf_counter()``); ``read()``: the attempts read so far."""
    if progress is None:
        return None

    def say(message: str) -> None:
        head, sep, rest = message.partition("k search: ")
        if sep and not head:
            used = time.perf_counter() - t0
            clock = (
                f"{used:.0f} s of {budget_s:.0f} s, {max(budget_s - used, 0):.0f} s left"
                if budget_s < 1e5
                else f"{used:.0f} s"
            )
            if attempts:
                clock += f"; attempt {read()} of {attempts}"
            message = f"k search [{clock}]: {rest}"
        progress(message)

    return say
