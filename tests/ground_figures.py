"""The README's photographed-ground table, re-measured on the held-out sequences of
tests/test_ground_vision.py (seeds 100-103), both detectors:

    python tests/ground_figures.py [PHOTO_M [EXPOSURE]]     (defaults 5 m, 1.0)
"""
from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE)]   # this checkout's flatnav, then the helpers
from ground_sequences import run_sequence  # noqa: E402

SEEDS = (100, 101, 102, 103)


def main(photo_m: float = 5.0, exposure: float = 1.0) -> None:
    for ground in ("grass", "gravel", "brick"):
        for detector, overrides in (("local", {"confirm_frames": 2}), ("paper", {})):
            runs = [run_sequence(ground, s, photo_m=photo_m, detector=detector,
                                 overrides=overrides, exposure=exposure) for s in SEEDS]
            visible, detected = sum(r.visible for r in runs), sum(r.detected for r in runs)
            print(f"{ground:<7} {detector:<6} detected {detected}/{visible} "
                  f"({100 * detected / visible:.1f} %), max error "
                  f"{max(r.max_err_px for r in runs):.2f} px, torn frames detected "
                  f"{sum(r.torn_detected for r in runs)}/{sum(r.torn for r in runs)}, "
                  f"corrupted frames > 3 px {sum(r.corrupted_far for r in runs)}", flush=True)


if __name__ == "__main__":
    main(*(float(a) for a in sys.argv[1:3]))
