"""Stop signals (SIGINT, SIGTERM) that end a run cleanly instead of killing an FMU mid-call.

Python runs a signal handler in the main thread between two bytecodes, also while an FMU call
is in progress: a pythonfmu FMU runs its Python code in the host's interpreter, so the default
SIGINT handler raised KeyboardInterrupt inside the FMU's callback, which pythonfmu turns into
fmi2Fatal (the instance is then dead: "FMU 'vehicle' status 4 (fatal)"); SIGTERM's default
action ended the process without any cleanup (the extracted FMUs stayed in the temporary
folder). With :func:`stop_signals` active, a signal that arrives during an FMU call is held
until the call has returned (:class:`~.fmu.FmuSlave` brackets its calls with
:func:`enter_call` / :func:`leave_call`) and then raised as :class:`RunInterrupted`, a
KeyboardInterrupt: the run ends through its ordinary cleanup (instances freed, extraction
folders removed, partial results kept) and the command line exits with 128 + the signal number
(130 for SIGINT, 143 for SIGTERM), as a shell does.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

__all__ = ["RunInterrupted", "enter_call", "leave_call", "stop_signals"]


class RunInterrupted(KeyboardInterrupt):
    """A run stopped by a signal. ``signal_number``; ``exit_code`` = 128 + it (the shell's
    convention); ``results_path``: the folder that holds the partial results, when known."""

    def __init__(self, signal_number: int, results_path: str | None = None):
        super().__init__(signal_number)
        self.signal_number = signal_number
        self.results_path = results_path

    @property
    def signal_name(self) -> str:
        try:
            return signal.Signals(self.signal_number).name
        except ValueError:
            return f"signal {self.signal_number}"

    @property
    def exit_code(self) -> int:
        return 128 + self.signal_number

    def __str__(self) -> str:
        where = f"; partial results are in {self.results_path}" if self.results_path else ""
        return f"interrupted by {self.signal_name}{where}"


_calls_in_progress = 0
_pending: int | None = None


def _handle(signal_number: int, frame: object) -> None:
    global _pending
    if _calls_in_progress > 0:
        _pending = signal_number  # raised by leave_call, once the FMU has returned
        return
    raise RunInterrupted(signal_number)


def enter_call() -> None:
    """Mark the start of an FMU call (a signal now waits for its end)."""
    global _calls_in_progress
    _calls_in_progress += 1


def leave_call(raise_pending: bool = True) -> None:
    """Mark the end of an FMU call; raise RunInterrupted for a signal that arrived during it
    (unless ``raise_pending`` is false: then the next call, or the end of
    :func:`stop_signals`, raises it)."""
    global _calls_in_progress
    _calls_in_progress -= 1
    if raise_pending and _pending is not None:  # (the test of raise_pending_signal, inlined)
        raise_pending_signal()


def raise_pending_signal() -> None:
    """Raise RunInterrupted for a held signal, if any and no FMU call is in progress."""
    global _pending
    if _pending is not None and _calls_in_progress == 0:
        signal_number, _pending = _pending, None
        raise RunInterrupted(signal_number)


def _default_handler(signal_number: int) -> object:
    return signal.default_int_handler if signal_number == signal.SIGINT else signal.SIG_DFL


@contextmanager
def stop_signals(signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM),
                 only_default: bool = False) -> Iterator[None]:
    """Within the block, the given signals raise :class:`RunInterrupted`, held back while an
    FMU call is in progress. ``only_default``: take over only the signals that still have
    Python's default handling (so that an application's own handler is left alone). Does
    nothing outside the main thread (Python delivers signals to the main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    for number in signals:
        current = signal.getsignal(number)
        if current is _handle or (only_default and current is not _default_handler(number)):
            continue
        previous[number] = signal.signal(number, _handle)
    global _pending
    try:
        yield
        raise_pending_signal()
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
        if previous:  # a signal held while an error ended the block: the error is reported
            _pending = None
