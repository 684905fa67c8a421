"""A recording written on a thread of its own: the in-process flight's tap.

``flatnav run --inproc`` (and every campaign run) is one thread. What its recording costs,
mostly the camera frames' PNG and the chunks' zstd (both in C, without the GIL), runs on a
second core beside the loop. The messages reach the file in the order they were published,
through one queue and one writer, so the file is byte for byte what a write on the loop's
thread makes. The queue is bounded: a writer that falls behind holds the loop back, and no
message is dropped.

A write that fails (a full disk) is raised on the loop's next :meth:`BackgroundLog.write`
(or by :meth:`BackgroundLog.close` if none comes), as a write on the loop's thread raised it;
the log counts what it could not write from then on.
"""

from __future__ import annotations

import queue
import threading

from services.mcap_log import McapLog

QUEUE_MESSAGES = 1024   # at most ~80 MB of camera frames waiting


class BackgroundLog:
    def __init__(self, log: McapLog):
        self.log = log
        self._queue: queue.Queue[tuple[str, bytes, float] | None] = queue.Queue(QUEUE_MESSAGES)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()

    def write(self, key: str, payload: bytes, t: float) -> None:
        self._raise_once()
        self._queue.put((key, payload, t))

    def close(self) -> None:
        """Write what is queued, then end the file."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        try:
            self._raise_once()
        finally:
            self.log.close()

    def _raise_once(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            try:
                self.log.write(*item)
            except BaseException as exc:   # McapLog counts what it cannot write from here on
                if self._error is None:
                    self._error = exc
