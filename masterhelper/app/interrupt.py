"""Ctrl-C and SIGTERM as a polled flag, so a long job keeps what it computed."""

from __future__ import annotations

import signal


class Interrupt:
    """Turns SIGINT and SIGTERM (what ``timeout``, batch schedulers and Dask send)
    into a polled flag while a job is going, so the log so far is kept and written.

    In a thread other than the main one (a Dask worker's task) signals are left alone.

    Attributes:
        flag: True once a signal arrived.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.flag = False
        self._old = {}

    def __enter__(self) -> Interrupt:
        for signum in self.SIGNALS:
            try:
                self._old[signum] = signal.signal(signum, self._handle)
            except ValueError:  # not the main thread: leave the signals alone
                break
        return self

    def _handle(self, signum, frame) -> None:
        self.flag = True

    def __exit__(self, *exc) -> bool:
        for signum, old in self._old.items():
            if old is not None:  # None: a handler not installed from Python
                signal.signal(signum, old)
        self._old = {}
        return False
