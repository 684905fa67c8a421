"""The figures of docs/vision.md: the split it fixes (tuning or held-out sequences of
tests/ground_sequences.py), per ground, for the local detector and the paper's:

    python tests/ground_figures.py held-out|tuning [SEEDS [SKIP]]

SEEDS: how many of the split's seeds (default: all), after the first SKIP (default 0):
``held-out 8`` runs seeds 100-107, ``held-out 8 8`` seeds 108-115, ``held-out 8 24`` seeds
124-131, ``held-out 8 32`` seeds 132-139 (the learned verifier's, docs/vision.md), ``held-out
8 40`` seeds 140-147 (the whole-frame tear check's). Every held-out seed has now been seen: a
next measurement needs new ones (148 on).

Per ground and detector: visible clean frames, detections within 3 px of the truth, wrong
locks (detections of clean or corrupted frames more than 3 px and more than 5 px off; a
detection while the target is out of view counts as wrong), median and largest error of the
detections, torn frames taken, visible clean frames the whole-frame tear check refuses
(flatnav/tear_check.py; the detectors ask it only when a detection would go out, so this
bounds its false refusals; 0 on a checkout without it).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE)]   # this checkout's flatnav, then the helpers
from ground_sequences import run_sequence  # noqa: E402

# docs/vision.md, "The split": (grounds, photograph widths, clutter densities, seeds)
SPLIT = {"tuning": (("grass", "gravel"), (6.0, 20.0, 30.0), (0.0, 1.0), range(0, 8)),
         "held-out": (("brick", "moon", "grass", "gravel"), (4.0, 5.0, 12.0, 40.0), (0.0, 1.0),
                      range(100, 148))}
DETECTORS = (("local", {"confirm_frames": 3}), ("paper", {}))   # as the ground scenarios


def figures(split: str, n_seeds: int | None = None, detectors=DETECTORS,
            skip: int = 0) -> list[dict]:
    grounds, widths, clutters, seeds = SPLIT[split]
    seeds = list(seeds)[skip:][:n_seeds]
    rows = []
    for ground in grounds:
        for photo_m in widths:
            for clutter in clutters:
                for detector, overrides in detectors:
                    runs = [run_sequence(ground, s, photo_m=photo_m, clutter=clutter,
                                         detector=detector, overrides=overrides)
                            for s in seeds]
                    errors = [e for r in runs for e in r.errors]
                    rows.append({
                        "ground": ground, "photo_m": photo_m, "clutter": clutter,
                        "detector": detector, "visible": sum(r.visible for r in runs),
                        "detected": sum(r.detected for r in runs),
                        "wrong3": sum(r.far for r in runs),
                        "wrong5": sum(e > 5.0 for e in errors), "detections": len(errors),
                        "median": float(np.median(errors)) if errors else float("nan"),
                        "max": max(errors, default=float("nan")),
                        "torn": sum(r.torn for r in runs),
                        "torn_taken": sum(r.torn_detected for r in runs),
                        "clean_torn": sum(r.clean_torn for r in runs)})
                    print(_line(rows[-1]), flush=True)
    return rows


def _line(r: dict) -> str:
    return (f"| {r['ground']} | {r['photo_m']:g} | {r['clutter']:g} | {r['detector']} | "
            f"{r['detected']}/{r['visible']} ({100 * r['detected'] / max(r['visible'], 1):.1f} %)"
            f" | {r['wrong3']} | {r['wrong5']} | {r['median']:.2f} | {r['max']:.1f} | "
            f"{r['torn_taken']}/{r['torn']} | {r['clean_torn']} |")


if __name__ == "__main__":
    print("| ground | photo m | clutter | detector | within 3 px | wrong > 3 px | wrong > 5 px "
          "| median px | max px | torn taken | clean refused torn |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|")
    figures(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else None,
            skip=int(sys.argv[3]) if len(sys.argv) > 3 else 0)
