"""services/runtime.py's StopRequest: what a service's SIGTERM/SIGINT handler sets. The
handler runs in the main thread between two of its bytecodes, wherever it is: it must not
wait for anything that thread holds (``threading.Event.set`` did, inside ``Event.wait``, and
a recorder hung on SIGTERM until it was killed)."""
import os
import signal
import threading
import time

import pytest

from services.runtime import StopRequest


@pytest.mark.timeout(30)
def test_a_signal_landing_in_a_pause_stops_the_loop_at_once():
    stop = StopRequest()
    previous = signal.signal(signal.SIGUSR1, lambda signum, _frame: stop.request(signum))
    sender = threading.Timer(0.1, os.kill, (os.getpid(), signal.SIGUSR1))
    try:
        start = time.monotonic()
        sender.start()
        while not stop.requested and time.monotonic() - start < 5.0:
            stop.pause(0.02)   # the batched loop's wait (services/runtime.py, BATCH_S)
        assert stop.requested and time.monotonic() - start < 1.0
    finally:
        sender.cancel()
        signal.signal(signal.SIGUSR1, previous)


def test_nothing_is_requested_until_asked():
    stop = StopRequest()
    assert not stop.requested
    stop.request()
    stop.request()
    assert stop.requested
