"""The lockstep barrier: the sim advances only when the nodes that must keep up have.

Pure bookkeeping, no transport: the sim holds a :class:`Barrier`, each node that
joins holds a :class:`Member`. Messages between them are ``lockstep/ack``
(:class:`flatnav.messages.LockstepAck`).

- A member acknowledges an input once it has processed it, and says from which
  ``sim/state`` time it must be waited for again (``next_t``; None: never). The
  first state is always awaited, so the barrier knows each member's ``next_t``.
- The barrier awaits a member's ack of every state at or after that member's
  ``next_t`` (:meth:`Barrier.state_published`), and of any other input the sim
  asks for explicitly (:meth:`Barrier.expect`: the planner's ack of each frame's
  target while the mission still uses targets).
- The sim steps only when nothing is awaited (:attr:`Barrier.open`).
- Acks are cumulative: a member processes each input key in time order, so its ack of
  ``(key, t)`` also acknowledges every earlier input on that key. A barrier that starts
  over (a restarted sim) is given the latest ack and does not await again what a
  member has already acknowledged.
- Acks are ordered per key: one older than the latest on its key (a resend, or the
  bus's memory delivered late) changes nothing, its ``next_t`` included.

So a node's logic never falls behind the sim, whatever the transport's timing:
the same flight on every transport and at every speed (docs/services.md).
"""

from __future__ import annotations

import math
from typing import Iterable

from flatnav.messages import SIM_STATE, LockstepAck

Await = tuple[str, str, float]   # (member, input key after the prefix, input time)


class Barrier:
    """The waiting side (the sim)."""

    def __init__(self, members: Iterable[str]):
        self.next_state_t: dict[str, float | None] = {m: 0.0 for m in members}
        self.awaiting: set[Await] = set()
        self.acked: dict[tuple[str, str], float] = {}   # (member, key) -> latest input_t

    def _acked(self, member: str, key: str, t: float) -> bool:
        return self.acked.get((member, key), -math.inf) >= t

    @property
    def open(self) -> bool:
        return not self.awaiting

    def state_published(self, t: float) -> None:
        """A state at ``t`` went out: await the members that asked to see it."""
        for member, next_t in self.next_state_t.items():
            if next_t is not None and t >= next_t and not self._acked(member, SIM_STATE.key, t):
                self.awaiting.add((member, SIM_STATE.key, t))

    def expect(self, key: str, t: float, members: Iterable[str] | None = None) -> None:
        """Await the ack of the input ``key`` at ``t`` (by every member, or these)."""
        for member in self.next_state_t if members is None else members:
            if not self._acked(member, key, t):
                self.awaiting.add((member, key, t))

    def waits_for(self, key: str) -> bool:
        return any(a[1] == key for a in self.awaiting)

    def awaits(self, key: str, t: float) -> bool:
        return any(a[1] == key and a[2] == t for a in self.awaiting)

    def release(self, key: str, members: Iterable[str] | None = None) -> None:
        """Stop waiting for acks of ``key`` (no longer needed), by every member or these."""
        who = set(self.next_state_t if members is None else members)
        self.awaiting = {a for a in self.awaiting if a[1] != key or a[0] not in who}

    def on_ack(self, ack: LockstepAck) -> None:
        if ack.service not in self.next_state_t:
            return   # not a member: its acks do not gate this barrier
        m, key = ack.service, ack.input
        if ack.input_t < self.acked.get((m, key), -math.inf):
            return   # stale (a resend or the bus's memory, overtaken): its next_t is old news
        self.acked[(m, key)] = ack.input_t
        self.awaiting = {a for a in self.awaiting
                         if not (a[0] == m and a[1] == key and a[2] <= ack.input_t)}
        self.next_state_t[m] = ack.next_t

    def waiting_on(self) -> list[str]:
        """The members whose acks are awaited (for a message naming who stalls the sim)."""
        return sorted({a[0] for a in self.awaiting})


class Member:
    """The acknowledging side (a node the sim must not outrun)."""

    def __init__(self, service: str):
        self.service = service
        self.next_state_t: float | None = 0.0   # the first state is always awaited
        self.acked: dict[str, float] = {}       # input key -> latest input time acknowledged

    def state_awaited(self, t: float) -> bool:
        return (self.next_state_t is not None and t >= self.next_state_t
                and t > self.acked.get(SIM_STATE.key, -math.inf))

    def acknowledged(self, key: str, t: float) -> bool:
        return t <= self.acked.get(key, -math.inf)

    def ack(self, key: str, input_t: float, now: float, next_t: float | None) -> LockstepAck:
        """The ack of input ``key`` at ``input_t``; wait for this member again from ``next_t``."""
        self.next_state_t = next_t
        self.acked[key] = max(self.acked.get(key, -math.inf), input_t)
        return LockstepAck(t=now, service=self.service, input=key, input_t=input_t,
                           next_t=next_t)
