"""Evidence over frames while the target is acquired (local detector; docs/vision.md,
"Evidence over frames").

A whole-frame search scores each candidate on one frame (flatnav.vision_local, step 4). On
ground with clutter at the robot's scale a stone or a dark gap scores within the frame's
noise of the robot, and which one is best changes from frame to frame: on the tuning set's
gravel photographed 20 m wide the robot scored 2.0-3.2, two stones 2.3-3.9, each the best on
some frames; the rule that the best two must differ by ``ambiguity_margin`` then refused
most frames, and the robot was never acquired. The robot and the clutter are static: each
is found again, a pixel or so away, in the next frame. So a candidate is judged by its mean
score over the last ``evidence_frames`` whole-frame searches, a search that did not find it
counting ``max_score`` (no better than the worst blob still taken for the robot): a blob
that scores like the robot only now and then stands apart from the robot, found in frame
after frame. The margin, the score limit and the confirmation by ``confirm_frames``
searches in a row are unchanged; ``evidence_frames = 1`` is the single frame.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

ASSOCIATE_PX = 4.0   # one blob from one search to the next: at 15 Hz the drift and the
#                      +-3 deg rocking move the ground about 1 px


@dataclass
class _Blob:
    u: float
    v: float
    scores: deque


class CandidateEvidence:
    """The blobs of the recent whole-frame searches and their scores."""

    def __init__(self, frames: int, missing_score: float):
        self._frames, self._missing = frames, missing_score
        self._blobs: list[_Blob] = []

    def _nearest(self, u: float, v: float) -> _Blob | None:
        near = [(math.hypot(b.u - u, b.v - v), i) for i, b in enumerate(self._blobs)]
        near = [d for d in near if d[0] <= ASSOCIATE_PX]
        return self._blobs[min(near)[1]] if near else None

    def score(self, u: float, v: float, own: float) -> float:
        """The mean score of the blob at (u, v) px with this search's ``own`` score."""
        blob = self._nearest(u, v)
        past = list(blob.scores)[-(self._frames - 1):] if blob and self._frames > 1 else []
        return (sum(past) + own) / (len(past) + 1)

    def update(self, ranked: tuple[tuple[float, float, float], ...]) -> None:
        """After a search: its candidates' (u, v, score), associated one to one with the
        blobs, nearest first; a blob not found scores ``missing_score``, a new one starts."""
        pairs = sorted((math.hypot(b.u - u, b.v - v), i, j)
                       for i, b in enumerate(self._blobs) for j, (u, v, _) in enumerate(ranked))
        blob_of: dict[int, int] = {}   # candidate -> its blob
        matched: set[int] = set()
        for d, i, j in pairs:
            if d <= ASSOCIATE_PX and i not in matched and j not in blob_of:
                blob_of[j] = i
                matched.add(i)
        for i, b in enumerate(self._blobs):
            if i not in matched:
                b.scores.append(self._missing)
        for j, (u, v, own) in enumerate(ranked):
            if j in blob_of:
                b = self._blobs[blob_of[j]]
                b.u, b.v = u, v
                b.scores.append(own)
            else:
                self._blobs.append(_Blob(u, v, deque([own], maxlen=self._frames)))
        self._blobs = [b for b in self._blobs if min(b.scores) < self._missing]

    def clear(self) -> None:
        self._blobs = []
