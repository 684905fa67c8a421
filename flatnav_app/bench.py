"""``flatnav bench``: the benchmark suite (entry-point layer: it reads the clock).

Figures go to a JSON file and a Markdown table beside it (docs/benchmarks.md);
whatever follows the ``NOTES_MARKER`` line in that file is kept. Targets are
reported, not asserted: a busy machine must not fail a test.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
import timeit
from pathlib import Path

from msgspec.structs import replace

from flatnav.config import Config
from flatnav.messages import (CONTROL_COMMAND, SIM_STATE, ControlCommand, RefPoint, decode,
                              encode)
from flatnav.state import VehicleState

NOTES_MARKER = "<!-- notes: kept by flatnav bench -->"
CODEC_CALLS = 20000   # calls per timing of one codec operation


def _median_ms(fn, repeat: int) -> float:
    fn()  # warm-up
    samples = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(samples)


def bench_planner(repeat: int) -> dict:
    from flatnav.planner import PlanRequest, plan

    base = Config()
    cfg = replace(base, planner=replace(base.planner, rate_hz=1000.0))
    req = PlanRequest(0.0, cfg.path.start_px, 0.0, 0.0, cfg.mission.altitude_m, 0.0)
    ms = _median_ms(lambda: plan(cfg, req), repeat)
    return {"name": "plan_15s_at_1kHz", "value": round(ms, 2), "unit": "ms", "target": "<= 50",
            "runs": repeat,
            "ok": ms <= 50.0, "detail": "paper path, unicycle robot, 15001 samples, checks included"}


def bench_mission_inproc(repeat: int) -> dict:
    import tempfile

    from services.scenarios import load_scenario
    from services.inproc import run_inproc

    _, cfg = load_scenario("paper")
    factors = []
    for _ in range(max(1, repeat // 5)):
        with tempfile.TemporaryDirectory() as tmp:
            m = run_inproc(cfg, Path(tmp), progress=False)
        factors.append(m["sim_s"] / m["wall_s"])
    f = statistics.median(factors)
    return {"name": "mission_paper_inproc", "value": round(f, 1), "unit": "x", "target": ">= 50",
            "runs": len(factors),
            "ok": f >= 50.0, "detail": f"--inproc paper, {m['sim_s']:.1f} s simulated, frames, "
                                       "vision and MCAP recording included (sim time / wall time)"}


def bench_mission_zenoh(repeat: int) -> dict:
    import tempfile

    from services.launcher import run_zenoh
    from services.processes import clean_env
    from services.scenarios import load_scenario, scenario_path

    _, cfg = load_scenario("paper")
    env = clean_env(os.environ)
    factors = []
    for _ in range(max(1, repeat // 5)):
        with tempfile.TemporaryDirectory() as tmp:
            m = run_zenoh(cfg, str(scenario_path("paper")), Path(tmp), progress=False, env=env)
        factors.append(m["sim_s"] / m["wall_s"])
    f = statistics.median(factors)
    return {"name": "mission_paper_zenoh_lockstep", "value": round(f, 1), "unit": "x",
            "target": ">= 5", "ok": f >= 5.0, "runs": len(factors),
            "detail": f"flatnav run paper: 5 services + router on loopback, lockstep, recorder on, "
                      f"{m['sim_s']:.1f} s simulated (sim time / wall time, start-up excluded)"}


def bench_round_trip(repeat: int) -> dict:
    from services.bench_zenoh import round_trips

    r = round_trips(n=200 * repeat)
    return {"name": "state_to_command_round_trip", "value": round(r["ratio"], 2), "unit": "x",
            "target": "<= 1.5", "ok": r["ratio"] <= 1.5, "runs": r["n"],
            "detail": f"median sim/state -> control/command through the control service "
                      f"{r['control_us']:.0f} us vs a bare zenoh-python ping-pong "
                      f"{r['bare_us']:.0f} us ({r['payload_bytes']} B), same router, same run"}


def _codec_us(fn) -> float:
    return min(timeit.repeat(fn, number=CODEC_CALLS, repeat=5)) / CODEC_CALLS * 1e6


def bench_codec(repeat: int) -> list[dict]:
    """Encode and decode (typed, validated) of the two messages on the lockstep round trip."""
    state = VehicleState(12.345678901234, 1.2345678, -2.3456789, 14.99999, 0.123, -0.456,
                         0.001, 0.01, -0.02, 0.3, 0.001, -0.002, 0.0003)
    command = ControlCommand(t=12.34, u=[9.81, 0.01, -0.02, 0.003],
                             thrust=[1.64, 1.65, 1.63, 1.66],
                             ref=RefPoint(x=1.0, y=2.0, z=15.0, yaw=0.3), mode="track",
                             saturated=False)
    out = []
    for topic, msg in ((SIM_STATE, state), (CONTROL_COMMAND, command)):
        payload = encode(msg)
        for op, fn in (("encode", lambda: encode(msg)), ("decode", lambda: decode(topic, payload))):
            us = _codec_us(fn)
            out.append({"name": f"{op}_{topic.key.replace('/', '_')}", "value": round(us, 2),
                        "unit": "us", "target": None, "ok": None, "runs": CODEC_CALLS,
                        "detail": f"{op} of one {topic.key} message ({len(payload)} B), msgspec "
                                  "typed codec, best of 5"})
    return out


def bench_vision_local(repeat: int) -> list[dict]:
    """The local detector on photographed gravel at 15 m (scenario ground-gravel): per frame
    through the pipeline while tracking (zone of interest), and over the whole frame."""
    import numpy as np

    from flatnav.render import Renderer
    from flatnav.state import VehicleState
    from flatnav.vision_local import detect_local
    from flatnav.vision_pipeline import VisionPipeline
    from services.scenarios import load_scenario

    _, cfg = load_scenario("ground-gravel")
    renderer = Renderer(cfg.camera, cfg.target, cfg.sim, cfg.vehicle)
    (tx, ty), n = cfg.target.xy, 60
    frames = [renderer.render(VehicleState.at_rest(k / 15, tx - 4.0 + 0.05 * k, ty - 2.0, 15.0),
                              np.random.default_rng(k)) for k in range(n)]

    def tracked() -> None:
        pipeline = VisionPipeline(cfg.vision, cfg.camera, cfg.target)
        for k, f in enumerate(frames):
            pipeline.process(f, k / 15, 15.0)

    def whole() -> None:
        for f in frames:
            detect_local(f, 15.0, cfg.vision, cfg.camera, cfg.target)

    per_tracked, per_whole = _median_ms(tracked, repeat) / n, _median_ms(whole, repeat) / n
    return [{"name": "vision_local_tracked_frame", "value": round(per_tracked, 3), "unit": "ms",
             "target": "<= 0.5", "ok": per_tracked <= 0.5, "runs": repeat,
             "detail": "VisionPipeline.process with the local detector, photographed gravel, "
                       "15 m, in the zone of interest (Kalman included), per frame"},
            {"name": "vision_local_whole_frame", "value": round(per_whole, 3), "unit": "ms",
             "target": None, "ok": None, "runs": repeat,
             "detail": "detect_local over the whole 320x240 frame (search, no track), per frame"}]


def _met(r: dict) -> str:
    return {True: "ok", False: "MISSED", None: "-"}[r["ok"]]


BENCHMARKS = (bench_codec, bench_planner, bench_mission_inproc, bench_mission_zenoh,
              bench_round_trip, bench_vision_local)


def run_benchmarks(out: Path, quick: bool = False) -> int:
    repeat = 3 if quick else 15
    results = []
    for bench in BENCHMARKS:
        got = bench(repeat)
        for r in got if isinstance(got, list) else [got]:
            results.append(r)
            print(f"{r['name']:<28} {r['value']:>10} {r['unit']:<4} target {r['target'] or '-':<8} "
                  f"{_met(r)}  {r['detail']}", flush=True)
    report = {"machine": f"{platform.machine()}, {platform.python_implementation()} "
                         f"{platform.python_version()}", "date": time.strftime("%Y-%m-%d"),
              "results": results}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    md = out.with_suffix(".md")
    lines = ["# Benchmarks", "", f"Measured by `flatnav bench` on {report['machine']}, "
             f"{report['date']}: medians over the runs (or round trips) shown.", "",
             "| benchmark | value | target | met | runs | what |", "|---|---|---|---|---|---|"]
    lines += [f"| {r['name']} | {r['value']} {r['unit']} | "
              f"{r['target'] + ' ' + r['unit'] if r['target'] else '-'} | "
              f"{ {True: 'yes', False: 'no', None: '-'}[r['ok']]} | {r['runs']} | {r['detail']} |"
              for r in results]
    notes = md.read_text().partition(NOTES_MARKER)[2] if md.exists() else ""
    md.write_text("\n".join(lines) + "\n\n" + NOTES_MARKER + (notes or "\n"))
    print(f"wrote {out} and {md}")
    return 0
