"""``flatnav bench``: the benchmark suite (entry-point layer: it reads the clock).

Figures go to a JSON file and a Markdown table beside it (docs/benchmarks.md);
whatever follows the ``NOTES_MARKER`` line in that file is kept. Targets are
reported, not asserted: a busy machine must not fail a test.
"""

from __future__ import annotations

import json
import math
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
from flatnav_app.bench_campaign import bench_campaign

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


def bench_planner(repeat: int, ctx: dict) -> dict:
    from flatnav.planner import PlanRequest, plan

    base = Config()
    cfg = replace(base, planner=replace(base.planner, rate_hz=1000.0))
    req = PlanRequest(0.0, cfg.path.start_px, 0.0, 0.0, cfg.mission.altitude_m, 0.0)
    ms = _median_ms(lambda: plan(cfg, req), repeat)
    return {"name": "plan_15s_at_1kHz", "value": round(ms, 2), "unit": "ms", "target": "<= 50",
            "runs": repeat,
            "ok": ms <= 50.0, "detail": "paper path, unicycle robot, 15001 samples, checks included"}


def _row(name: str, value: float, unit: str, target: str | None, ok: bool | None, runs: int,
         detail: str, digits: int = 2) -> dict:
    return {"name": name, "value": round(value, digits), "unit": unit, "target": target,
            "ok": ok, "runs": runs, "detail": detail}


def bench_mission_inproc(repeat: int, ctx: dict) -> dict:
    from services.inproc import run_inproc
    from services.scenarios import load_scenario

    _, cfg = load_scenario("paper")
    factors = []
    for i in range(max(1, repeat // 5)):
        out = ctx["tmp"] / f"inproc{i}"
        m = run_inproc(cfg, out, progress=False)
        ctx.setdefault("recording", out / "flight.mcap")   # the frames and load of later benches
        ctx.setdefault("inproc_metrics", m)                  # lockstep at 100 Hz (real time's)
        factors.append(m["sim_s"] / m["wall_s"])
    f = statistics.median(factors)
    return _row("mission_paper_inproc", f, "x", ">= 50", f >= 50.0, len(factors),
                f"--inproc paper, {m['sim_s']:.1f} s simulated, frames, vision and MCAP "
                f"recording included (sim time / wall time; fastest run {max(factors):.1f}x)", 1)


def bench_mission_zenoh(repeat: int, ctx: dict) -> list[dict]:
    """Lockstep flights over Zenoh; the peak RSS of every service in the first one, against
    a bare zenoh-python process (bench_startup measures it in the same run)."""
    from services.bench.runs import fly
    from services.scenarios import load_scenario, scenario_path

    _, cfg = load_scenario("paper")
    flights = [fly(cfg, str(scenario_path("paper")), ctx["tmp"] / f"lockstep{i}", False)
               for i in range(max(1, repeat // 5))]
    factors = [f["sim_s"] / f["wall_s"] for f in flights]
    x = statistics.median(factors)
    rows = [_row("mission_paper_zenoh_lockstep", x, "x", ">= 10", x >= 10.0, len(factors),
                 f"flatnav run paper: {len(flights[0]['rss_mib'])} services on a router of the "
                 f"bench (loopback), lockstep, recorder on, {flights[0]['sim_s']:.1f} s simulated "
                 "(sim time / wall time, start-up excluded)", 1)]
    ctx["rss_mib"] = flights[0]["rss_mib"]
    cpu = {n: c for n, c in flights[0]["cpu_s"].items() if c is not None}
    rows.append(_row("mission_paper_zenoh_cpu", sum(cpu.values()), "s", None, None, 1,
                     f"CPU seconds of the services from the first state to the end of the "
                     f"first lockstep flight ({flights[0]['wall_s']:.1f} s wall, "
                     f"{os.cpu_count()} cores): "
                     + ", ".join(f"{n} {c:.2f}" for n, c in sorted(cpu.items()))))
    return rows


def bench_rss(repeat: int, ctx: dict) -> list[dict]:
    bare = ctx["bare_rss_mib"]
    return [_row(f"peak_rss_{name}", mib, "MiB", None, None, 1,
                 f"VmHWM of the {name} service over a lockstep paper flight; "
                 f"{mib / bare:.1f}x a bare zenoh-python process ({bare:.0f} MiB)", 0)
            for name, mib in sorted(ctx["rss_mib"].items()) if mib is not None]


def bench_startup(repeat: int, ctx: dict) -> list[dict]:
    from services.bench.runs import BARE_NAME, startup_times

    r = startup_times(max(1, repeat // 3))
    ctx["bare_rss_mib"] = r["bare_rss_mib"]
    bare = r["startup_s"][BARE_NAME]
    rows = [_row("startup_bare_zenoh", bare * 1e3, "ms", None, None, r["runs"],
                 "spawn to liveliness token: python, zenoh-python, a session, a token", 0)]
    rows += [_row(f"startup_{name}", s * 1e3, "ms", None, None, r["runs"],
                  f"python -m services.node {name}: spawn to liveliness token, "
                  f"{s / bare:.1f}x the bare zenoh-python child", 0)
             for name, s in r["startup_s"].items() if name != BARE_NAME]
    return rows


def bench_round_trip(repeat: int, ctx: dict) -> dict:
    from services.bench.round_trip import round_trips

    r = round_trips(n=100 * repeat)
    spread = f"{min(r['round_ratios']):.2f}-{max(r['round_ratios']):.2f}"
    layers = ", ".join(f"{k} {us:.0f} us" for k, us in r["median_us"].items())
    return _row("state_to_command_round_trip", r["ratio"], "x", "<= 1.5", r["ratio"] <= 1.5,
                r["n"], f"median sim/state -> control/command through the control service "
                f"{r['control_us']:.0f} us vs the fastest bare zenoh-python echo "
                f"{r['bare_us']:.0f} us ({r['payload_bytes']} B), same router, interleaved; "
                f"{len(r['round_ratios'])} rounds: {spread}; layer by layer "
                f"(services/bench/round_trip.py): {layers}")


def bench_vision(repeat: int, ctx: dict) -> dict:
    """The vision pipeline (public API) per frame against a bare OpenCV chain (threshold,
    opening, connected components) on the same frames of the paper flight."""
    import cv2
    import numpy as np

    from flatnav.messages import SIM_ALTIMETER, SIM_CAMERA, stamp_time
    from flatnav.vision_pipeline import VisionPipeline
    from services.mcap_log import load_messages
    from services.scenarios import load_scenario

    _, cfg = load_scenario("paper")
    msgs = load_messages(ctx["recording"])
    z_at = {a.t: a.z for a in msgs[SIM_ALTIMETER.key]}
    frames = []
    for img in msgs[SIM_CAMERA.key]:
        t = stamp_time(img.timestamp)
        frames.append((np.frombuffer(img.data, np.uint8).reshape(img.height, img.width), t,
                       z_at.get(t, cfg.mission.altitude_m)))
    v = cfg.vision
    kernel = np.ones((v.opening_px, v.opening_px), np.uint8)

    def pipeline() -> None:
        p = VisionPipeline(cfg.vision, cfg.camera, cfg.target)
        for frame, t, z in frames:
            p.process(frame, t, z)

    def bare() -> None:
        for frame, _, _ in frames:
            _, binary = cv2.threshold(frame, v.threshold, 255, cv2.THRESH_BINARY_INV)
            cv2.connectedComponentsWithStats(cv2.morphologyEx(binary, cv2.MORPH_OPEN, kernel))

    runs = max(1, repeat // 3)
    pipe_s, bare_s = [], []
    for _ in range(runs):   # interleaved: the load moves both alike
        pipe_s.append(_timed(pipeline))
        bare_s.append(_timed(bare))
    us = statistics.median(pipe_s) / len(frames) * 1e6
    bare_us = statistics.median(bare_s) / len(frames) * 1e6
    return _row("vision_per_frame", us, "us", None, None, runs * len(frames),
                f"VisionPipeline.process on the {len(frames)} frames of the paper flight "
                f"(detection, zone of interest, Kalman); {us / bare_us:.1f}x a bare OpenCV chain "
                f"on the whole frame ({bare_us:.0f} us: threshold, {v.opening_px} px opening, "
                "connected components)", 0)


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


RECORDER_LOAD = 10.0   # times the paper flight's real-time message rate


def bench_recorder(repeat: int, ctx: dict) -> list[dict]:
    from services.bench.runs import recorder_load

    r = recorder_load(ctx["recording"], RECORDER_LOAD, ctx["tmp"])
    return [_row("recorder_msgs_per_s", r["sent_per_s"], "msg/s", None, None, r["offered"],
                 f"the paper flight's {r['offered']} messages published to the recorder service "
                 f"at {RECORDER_LOAD:g}x real time (offered {r['offered_per_s']:.0f} msg/s, "
                 f"achieved {r['sent_per_s'] / r['offered_per_s']:.2f}x that, "
                 f"{r['mb_per_s']:.1f} MB/s)", 0),
            _row("recorder_drops_at_10x", r["drops"], "msgs", "== 0", r["drops"] == 0,
                 r["offered"], f"{r['recorded']} of {r['offered']} messages in the file", 0)]


PLAY_TOPICS = ("sim/state", "planner/plan", "control/command")   # the control loop's


def bench_play(repeat: int, ctx: dict) -> dict:
    """``flatnav play --rate 1`` of the control loop's topics of the in-process paper flight
    (bench_mission_inproc's recording): how far from its recorded offset each message
    arrives."""
    from services.bench.runs import play_timing

    r = play_timing(ctx["recording"], 1.0, PLAY_TOPICS)
    off = sorted(abs(x) for x in r["late_s"])
    p99 = off[min(len(off) - 1, int(0.99 * len(off)))] * 1e3 if off else float("nan")
    return _row("play_rate1_offset_p99", p99, "ms", "<= 20", p99 <= 20.0, len(off),
                f"{', '.join(PLAY_TOPICS)} of the --inproc paper flight ({r['scheduled']} "
                f"messages over {r['span_s']:.1f} s) played as its own process to a "
                f"subscriber here: |arrival - recorded offset|, both "
                f"from the first message; median {statistics.median(off) * 1e3:.2f} ms, max "
                f"{off[-1] * 1e3:.1f} ms; {r['received']} of {r['scheduled']} received, exit "
                f"code {r['exit_code']}")


REALTIME_RATES_HZ = (100.0, 500.0)   # the paper's control rate, and five times it


def bench_realtime(repeat: int, ctx: dict) -> list[dict]:
    """--realtime paper flights at each of ``REALTIME_RATES_HZ``, vision and recorder on:
    period jitter of sim/state as a subscriber sees it (against a bare Python timer loop at
    the same period), steps on an older command, tracking against lockstep at that rate."""
    import json

    from flatnav.config import config_to_dict
    from flatnav.metrics import compute_metrics
    from services.bench.runs import fly, period_jitter, timer_jitter
    from services.inproc import run_inproc
    from services.mcap_log import load_messages
    from services.scenarios import load_scenario

    _, paper = load_scenario("paper")
    rows = []
    for rate in REALTIME_RATES_HZ:
        cfg = replace(paper, control=replace(paper.control, rate_hz=rate))
        tag = f"{rate:g}hz"
        scenario = ctx["tmp"] / f"paper-{tag}.json"
        scenario.write_text(json.dumps(config_to_dict(cfg)))
        out = ctx["tmp"] / f"realtime-{tag}"
        period = 1.0 / rate
        f = fly(cfg, str(scenario), out, True)
        rt = compute_metrics(cfg, load_messages(out / "flight.mcap", f["prefix"]), f["wall_s"])
        lock = (ctx["inproc_metrics"] if rate == paper.control.rate_hz and "inproc_metrics" in ctx
                else run_inproc(cfg, ctx["tmp"] / f"lockstep-{tag}", progress=False))
        j = period_jitter(f["arrivals"], period)
        base = timer_jitter(period, min(5.0, f["wall_s"]))
        steps = max(1, len(f["arrivals"]))
        late = (f["late_steps"] or 0) / steps
        rms_rt = rt["rms_xy_m"] or math.inf   # None: nothing tracked (the flight did not get there)
        track = rms_rt / lock["rms_xy_m"]
        rows += [
            _row(f"realtime_{tag}_period_jitter_p99", j["p99_ms"], "ms", "<= 1",
                 j["p99_ms"] <= 1.0, j["n"],
                 f"--realtime paper at {rate:g} Hz: |sim/state interval - {period * 1e3:g} ms| "
                 f"at a subscriber, p99 (p50 {j['p50_ms']:.3f} ms); a bare Python timer loop "
                 f"at that period: p99 {base['p99_ms']:.3f} ms, p50 {base['p50_ms']:.3f} ms", 3),
            _row(f"realtime_{tag}_late_steps", late * 100, "%", "<= 1", late <= 0.01, steps,
                 f"steps flown on an older command ({f['late_steps']} of {steps}; "
                 f"{f['slips']} slips of the sim's clock)", 2),
            _row(f"realtime_{tag}_tracking", track, "x lockstep", "<= 2", track <= 2.0, 1,
                 f"horizontal RMS tracking error {rms_rt * 1e3:.3f} mm in real time "
                 f"against {lock['rms_xy_m'] * 1e3:.4f} mm in lockstep at the same rate "
                 f"(phase {rt['phase']})", 2)]
    return rows


SCALE_K = (1, 2, 4, 6, 8)   # vehicles on one router; --quick: 1 and 2
SCALE_K_QUICK = (1, 2)
SCALE_ALWAYS = 4            # flown whatever the late share: the growth needs a few points
SCALE_BREAK = 0.05          # past it, a late share far above 1 %: the sweep stops there
SHORT = "short"   # --quick: services/scenarios/short.toml, the path in 10 s


def _nan(x: float | None) -> float:
    return math.nan if x is None else x


def _scale_rows(r: dict, scenario: str, services: str) -> list[dict]:
    """The rows of one K of :func:`bench_scale`."""
    k, rt, late = r["k"], r["round_trip_ms"], r["late_share"]
    what = (f"{k} vehicle{'s' * (k > 1)} on one router, --realtime {scenario} at "
            f"{r['rate_hz']:g} Hz ({r['completed']} of {k} flights done"
            + (f"; failed: {'; '.join(r['errors'])}" if r["errors"] else "") + ")")
    return [
        _row(f"scale_k{k}_late_steps", _nan(late) * 100, "%", "<= 1",
             late is not None and late <= 0.01 and not r["errors"], r["steps"],
             f"{what}: steps flown on an older command, summed over the sims' logs "
             f"({r['late_steps']} of {r['steps']}; {r['slips']} slips of the sims' clocks); "
             f"the sims started within {_nan(r['start_spread_s']) * 1e3:.0f} ms", 2),
        _row(f"scale_k{k}_round_trip", rt["p50"] * 1e3, "us", None, None, rt["n"],
             f"{what}: sim/state of t -> control/command of t at one subscriber on the "
             f"router, median over all vehicles (p99 {rt['p99']:.2f} ms)", 0),
        _row(f"scale_k{k}_router_cpu", _nan(r["router_cpu_share"]) * 100, "% core", None,
             None, 1, f"{what}: the router process's CPU seconds / wall seconds over the "
             f"flights ({_nan(r['router_cpu_s']):.2f} s in {_nan(r['wall_s']):.1f} s)", 1),
        _row(f"scale_k{k}_vehicle_cpu", _nan(r["services_cpu_share"]) * 100, "% core", None,
             None, k, f"{what}: CPU seconds / wall seconds of one vehicle's services "
             f"({services}) from its first state to its end, mean over the vehicles "
             f"({os.cpu_count()} cores)", 1)]


def bench_scale(repeat: int, ctx: dict) -> list[dict]:
    """K whole flights in --realtime at once, each under its own prefix, on one router
    process (services/bench/scale.py): late steps, state -> command round trip and the
    router's CPU per K, then the largest K within 1 % and the cost per vehicle (fits)."""
    from services.bench.scale import linear_fit, scale_sweep
    from services.manifest import load_manifest
    from services.scenarios import load_scenario, scenario_path

    quick = ctx.get("quick", False)
    spec = SHORT if quick else "paper"
    name, cfg = load_scenario(spec)
    runs = scale_sweep(cfg, str(scenario_path(spec)), ctx["tmp"] / "scale",
                       SCALE_K_QUICK if quick else SCALE_K, SCALE_BREAK,
                       SCALE_K_QUICK[-1] if quick else SCALE_ALWAYS)
    services = ", ".join(load_manifest().names)
    rows = [row for r in runs for row in _scale_rows(r, name, services)]
    flown = [r for r in runs if not r["errors"] and r["late_share"] is not None
             and r["router_cpu_share"] is not None]
    held = [r["k"] for r in flown if r["late_share"] <= 0.01]
    tried = ", ".join(str(r["k"]) for r in runs)
    rows.append(_row("scale_max_k_within_1pct", max(held, default=0), "vehicles", None, None,
                     len(runs), f"the largest K with <= 1 % late steps, of K = {tried} "
                     + ("(--quick)" if quick else f"(past K = {SCALE_ALWAYS}, the sweep stops "
                        f"at the first K above {SCALE_BREAK:.0%}, or at {SCALE_K[-1]})")
                     + "; 0: not even one", 0))
    if len(flown) >= 2:
        ks = [r["k"] for r in flown]
        fitted = ", ".join(map(str, ks))

        def slope(figure) -> float:
            return linear_fit(ks, [figure(r) for r in flown])[0]

        p99 = slope(lambda r: r["round_trip_ms"]["p99"] * 1e3)
        late = slope(lambda r: r["late_share"] * 100)
        rows += [_row("scale_router_cpu_per_vehicle",
                      slope(lambda r: r["router_cpu_share"] * 100), "% core", None, None,
                      len(flown), "slope of a least-squares line through the router's CPU "
                      f"over K = {fitted}", 2),
                 _row("scale_round_trip_per_vehicle",
                      slope(lambda r: r["round_trip_ms"]["p50"] * 1e3), "us", None, None,
                      len(flown), f"slope of the median round trip over K = {fitted} (p99: "
                      f"{p99:.0f} us per vehicle; late steps: {late:.2f} % per vehicle)", 0)]
    return rows


def _codec_us(fn) -> float:
    return min(timeit.repeat(fn, number=CODEC_CALLS, repeat=5)) / CODEC_CALLS * 1e6


def bench_codec(repeat: int, ctx: dict) -> list[dict]:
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


def bench_vision_local(repeat: int, ctx: dict) -> list[dict]:
    """The local detector on photographed gravel at 15 m (scenario ground-gravel): per frame
    through the pipeline while tracking (zone of interest), and over the whole frame."""
    import numpy as np

    from flatnav.sim.render import Renderer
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


# order matters: the in-process flight's recording feeds vision and the recorder; start-up
# measures the bare process whose RSS the services' peak RSS is compared with
BENCHMARKS = (bench_codec, bench_planner, bench_mission_inproc, bench_vision, bench_vision_local,
              bench_startup, bench_mission_zenoh, bench_rss, bench_round_trip, bench_recorder,
              bench_realtime, bench_play, bench_scale, bench_campaign)


def run_benchmarks(out: Path, quick: bool = False) -> int:
    import tempfile

    repeat = 3 if quick else 15
    results = []
    load0 = [round(x, 2) for x in os.getloadavg()]   # 1, 5, 15 min: how shared the machine was
    with tempfile.TemporaryDirectory() as tmp:
        ctx = {"tmp": Path(tmp), "quick": quick}
        for bench in BENCHMARKS:
            got = bench(repeat, ctx)
            for r in got if isinstance(got, list) else [got]:
                results.append(r)
                print(f"{r['name']:<28} {r['value']:>10} {r['unit']:<5} target "
                      f"{r['target'] or '-':<8} {_met(r)}  {r['detail']}", flush=True)
    report = {"machine": f"{platform.machine()}, {platform.python_implementation()} "
                         f"{platform.python_version()}, {os.cpu_count()} cores",
              "date": time.strftime("%Y-%m-%d"),
              "load_average": {"start": load0, "end": [round(x, 2) for x in os.getloadavg()]},
              "results": results}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    md = out.with_suffix(".md")
    lines = ["# Benchmarks", "", f"Measured by `flatnav bench` on {report['machine']}, "
             f"{report['date']}: medians over the runs (or round trips) shown. Load average "
             f"(1, 5, 15 min) {load0} at the start, {report['load_average']['end']} at the end: "
             "on a shared machine, the ratios against baselines measured in the same run are "
             "the figures to compare.", "",
             "| benchmark | value | target | met | runs | what |", "|---|---|---|---|---|---|"]
    lines += [f"| {r['name']} | {r['value']} {r['unit']} | "
              f"{r['target'] + ' ' + r['unit'] if r['target'] else '-'} | "
              f"{ {True: 'yes', False: 'no', None: '-'}[r['ok']]} | {r['runs']} | {r['detail']} |"
              for r in results]
    notes = md.read_text().partition(NOTES_MARKER)[2] if md.exists() else ""
    md.write_text("\n".join(lines) + "\n\n" + NOTES_MARKER + (notes or "\n"))
    print(f"wrote {out} and {md}")
    return 0
