"""A Foxglove WebSocket client for the live view's tests (``flatnav run --live``,
``flatnav play --live``)."""
from __future__ import annotations

import asyncio
import json
import struct
import threading
import time


class LiveClient(threading.Thread):
    """A Foxglove WebSocket client (protocol foxglove.sdk.v1): subscribes to every channel
    advertised and counts the messages of each, with their arrival wall times, until the
    server closes (the end of the flight or of the play)."""

    def __init__(self, port: int):
        super().__init__(daemon=True)
        self.port = port
        self.channels: dict[int, dict] = {}
        self.arrivals: dict[str, list[float]] = {}
        self.payloads: dict[str, bytes] = {}
        self.statuses: list[dict] = []          # the server's status messages
        self.closed_at: float | None = None     # when the server closed (monotonic)
        self.error: Exception | None = None

    def run(self):
        try:
            asyncio.run(self._main())
        except Exception as exc:   # reported by the test
            self.error = exc

    async def _main(self):
        import websockets

        deadline = time.monotonic() + 60.0
        while True:
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{self.port}",
                                              subprotocols=["foxglove.sdk.v1"], max_size=None)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.2)
        topics: dict[int, str] = {}
        async with ws:
            while True:
                try:
                    m = await ws.recv()
                except websockets.ConnectionClosedOK:
                    self.closed_at = time.monotonic()
                    return
                if isinstance(m, str):
                    d = json.loads(m)
                    if d["op"] == "status":
                        self.statuses.append(d)
                    elif d["op"] == "advertise":
                        subs = []
                        for c in d["channels"]:
                            self.channels[c["id"]] = c
                            topics[len(topics) + 1] = c["topic"]
                            subs.append({"id": len(topics), "channelId": c["id"]})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    continue
                _, sid, _ = struct.unpack_from("<BIQ", m)
                topic = topics[sid]
                self.arrivals.setdefault(topic, []).append(time.monotonic())
                self.payloads[topic] = m[13:]
