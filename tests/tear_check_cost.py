"""The cost of the whole-frame tear check (flatnav/tear_check.py) per 320 x 240 frame, for
docs/vision.md ("Torn frames"):

    python tests/tear_check_cost.py [REPEATS]

Rendered frames (procedural soil, grass, gravel; clean and torn), each checked REPEATS times
(default 200) in 5 rounds; prints the best and the median round's time per frame. Not a
test: a timing depends on the machine and its load.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE)]   # this checkout's flatnav, then the helpers
from flatnav.config import VisionConfig  # noqa: E402
from flatnav.tear_check import is_torn  # noqa: E402
from test_tear_check import rendered, torn  # noqa: E402


def main(repeats: int = 200) -> None:
    cfg = VisionConfig()
    clean = [rendered(g, s) for g in ("procedural", "grass", "gravel") for s in range(2)]
    frames = clean + [torn(f, 100, i) for i, f in enumerate(clean)]
    for f in frames:
        is_torn(f, cfg)   # warm up
    rounds = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(repeats // len(frames) + 1):
            for f in frames:
                is_torn(f, cfg)
        rounds.append((time.perf_counter() - t0) / ((repeats // len(frames) + 1) * len(frames)))
    rounds.sort()
    print(f"is_torn, 320 x 240: best {rounds[0] * 1e3:.3f} ms, median {rounds[2] * 1e3:.3f} ms "
          f"per frame ({len(frames)} frames x {repeats // len(frames) + 1}, 5 rounds)")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 200)
