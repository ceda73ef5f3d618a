"""SIGINT and SIGTERM as requests that long work honours at a safe point.

Why this exists: Python runs a signal handler in the main thread between two bytecodes. A signal that
arrives while a numba kernel runs is handled when numba boxes the kernel's result, and the boxing of a
NamedTuple (``engine.run_steps`` returns the pair list as one) calls the tuple's Python constructor; the
default SIGINT handler raises KeyboardInterrupt there, numba does not check for it, and the process
crashes (measured: ``jamstress compress`` died with SIGSEGV, exit −11, 4 times out of 4; a 20-line numba
function returning a NamedTuple reproduces it, one returning plain arrays ends in SystemError instead).
A handler that only records the signal cannot fail there. ``deferred`` installs such handlers; the work
asks ``pending()`` where it can stop cleanly (``protocols.Compressor`` between relaxation chunks, the
ensemble driver between polls), and whatever was not consumed is re-delivered with the handlers of
before when the outermost ``deferred`` block ends, so a plain script still gets its KeyboardInterrupt
(or dies of SIGTERM), just after the kernel returned instead of inside it.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

BOTH = (signal.SIGINT, signal.SIGTERM)
_pending: list[int] = []
_depth = 0


class Interrupted(KeyboardInterrupt):
    """Work stopped at a safe point by ``signum``; ``checkpoint``: the file that resumes it (None: none written)."""

    def __init__(self, signum: int, checkpoint=None, detail: str = ""):
        super().__init__(signum, checkpoint, detail)
        self.signum = int(signum)
        self.checkpoint = checkpoint
        self.detail = detail

    @property
    def exit_status(self) -> int:
        """The shell's convention for a process ended by the signal: 128 + its number (130 SIGINT, 143 SIGTERM)."""
        return 128 + self.signum

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name


def _record(signum, frame) -> None:
    _pending.append(signum)


@contextmanager
def deferred(signals=BOTH):
    """Inside the block the given signals are recorded (``pending()``) instead of handled. Nested blocks keep
    the outermost one's handlers. Outside the main thread (where Python cannot set handlers) nothing changes.
    A signal the shell set to be ignored stays ignored (a background job's SIGINT, idle pool workers)."""
    global _depth
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    if _depth == 0:
        for s in signals:
            if signal.getsignal(s) not in (signal.SIG_IGN, None):  # None: a handler not set from Python
                previous[s] = signal.signal(s, _record)
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if _depth == 0:
            for s, handler in previous.items():
                signal.signal(s, handler)
            waiting = [s for s in dict.fromkeys(_pending) if s in previous]
            _pending.clear()
            for s in waiting:  # the handler of before, now that it is safe (KeyboardInterrupt, or termination)
                signal.raise_signal(s)


def record_only(signals=BOTH) -> None:
    """For a pool worker while it waits for work: the signals are recorded and nothing else (a sample it then
    runs stops at once, with its checkpoint); call it in the worker's initializer."""
    for s in signals:
        signal.signal(s, _record)


def around_kernels():
    """``deferred`` for the signals whose handler is Python code (SIGINT's KeyboardInterrupt, a handler of the
    caller's): the ones that could run inside numba's boxing. A default SIGTERM still ends the process at once."""
    return deferred(tuple(s for s in BOTH if callable(signal.getsignal(s))))


def pending() -> int | None:
    """The first signal recorded and not yet consumed, or None."""
    return _pending[0] if _pending else None


def consume() -> int | None:
    """The first pending signal, which is then no longer pending (nor re-delivered); None if there is none."""
    first = pending()
    _pending.clear()
    return first
