"""The process-level benchmarks of ``flatnav bench`` (flatnav_app/bench.py), apart from the
runtime: ``runs`` (flights, start-up, recorder load, play timing, timer jitter), ``probe``
(the real-time arrivals of ``sim/state``, a process of its own), ``round_trip`` (the bus's
round trip by layer, with its echo child) and ``scale`` (K vehicles on one router)."""
