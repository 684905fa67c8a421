"""A Foxglove WebSocket client for the live view's tests (``flatnav run --live``,
``flatnav play --live``)."""
from __future__ import annotations

import asyncio
import json
import struct
import threading
import time

from flatnav.messages import SIM_CAMERA


class LiveClient(threading.Thread):
    """A Foxglove WebSocket client (protocol foxglove.sdk.v1): subscribes to every channel
    advertised and counts the messages of each, with their arrival wall times."""

    def __init__(self, port: int, seconds: float):
        super().__init__(daemon=True)
        self.port, self.seconds = port, seconds
        self.channels: dict[int, dict] = {}
        self.arrivals: dict[str, list[float]] = {}
        self.payloads: dict[str, bytes] = {}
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
        end = None
        async with ws:
            while end is None or time.monotonic() < end:
                try:
                    m = await asyncio.wait_for(ws.recv(), 1.0)
                except asyncio.TimeoutError:
                    continue
                if isinstance(m, str):
                    d = json.loads(m)
                    if d["op"] == "advertise":
                        subs = []
                        for c in d["channels"]:
                            self.channels[c["id"]] = c
                            topics[len(topics) + 1] = c["topic"]
                            subs.append({"id": len(topics), "channelId": c["id"]})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    continue
                _, sid, _ = struct.unpack_from("<BIQ", m)
                topic = topics[sid]
                if end is None and topic.endswith(SIM_CAMERA.key):
                    end = time.monotonic() + self.seconds   # count from the first frame
                self.arrivals.setdefault(topic, []).append(time.monotonic())
                self.payloads[topic] = m[13:]
