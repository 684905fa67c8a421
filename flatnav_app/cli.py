"""The ``flatnav`` command (docs/conventions.md, the command line): the entry-point layer.

Exit codes: 0 success, 1 replay mismatch or a flight that failed (a service
crashed for good, lockstep stalled), 2 bad usage or config, 3 infeasible plan
or a mission that aborted. Errors are one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from flatnav.config import Config, ConfigError
from flatnav.messages import PlanCheck, encode
from services.manifest import ManifestError, load_manifest

EXIT_OK, EXIT_MISMATCH, EXIT_USAGE, EXIT_INFEASIBLE = 0, 1, 2, 3
EXIT_FAILED = EXIT_MISMATCH
LIVE_PORT = 8765          # the Foxglove WebSocket of flatnav run --live (Foxglove's default)


def _fail(message: str, code: int = EXIT_USAGE) -> int:
    print(f"flatnav: error: {message}", file=sys.stderr)
    return code


def _checks_table(checks: list[PlanCheck]) -> str:
    rows = [("check", "result", "worst t [s]", "value", "limit", "detail")]
    for c in checks:
        result = "ok" if c.ok else ("WARN" if c.level == "warning" else "FAIL")
        t = "" if c.t is None else f"{c.t:.2f}"
        value = "" if c.value is None else f"{c.value:.4g} {c.unit}".strip()
        limit = "" if c.limit is None else f"{c.limit:g} {c.unit}".strip()
        rows.append((c.name, result, t, value, limit, c.detail))
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    return "\n".join("  ".join(r[i].ljust(widths[i]) for i in range(5)) + "  " + r[5] for r in rows)


def plan_from_scenario(cfg: Config):
    """Step 1 offline, from the scenario's expected first detection at the search altitude."""
    from flatnav.planner import PlanRequest, plan

    m = cfg.mission
    req = PlanRequest(0.0, cfg.path.start_px, m.start_xy[0], m.start_xy[1], m.altitude_m, m.start_yaw)
    return plan(cfg, req)


def cmd_plan(args) -> int:
    from flatnav.planner import plan_message
    from flatnav_app.plots import plot_plan
    from services.scenarios import load_scenario

    name, cfg = load_scenario(args.scenario)
    result = plan_from_scenario(cfg)
    msg = plan_message(result)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "plan.json").write_bytes(encode(msg))
    plot_plan(msg, out / "plan.png", cfg.camera.width, cfg.camera.height)
    print(f"scenario {name}: {cfg.planner.robot} virtual robot, path {cfg.path.shape} "
          f"{tuple(cfg.path.start_px)} -> {tuple(cfg.path.end_px)} px over "
          f"[{cfg.path.t_i:g}, {cfg.path.t_f:g}] s at {cfg.mission.altitude_m:g} m")
    print(_checks_table(msg.checks))
    print(f"wrote {out / 'plan.json'} and {out / 'plan.png'}")
    if not result.feasible:
        reasons = "; ".join(f"{c.name}: {c.detail}" for c in result.failed())
        return _fail(f"plan infeasible: {reasons}", EXIT_INFEASIBLE)
    return EXIT_OK


SUMMARY_KEYS = (("rms_xy_m", "m", "horizontal tracking error, RMS"),
                ("max_xy_m", "m", "horizontal tracking error, max"),
                ("rms_z_m", "m", "altitude tracking error, RMS"),
                ("estimate_rms_xy_m", "m", "estimate - truth, horizontal, RMS (tracking)"),
                ("estimate_rms_z_m", "m", "estimate - truth, altitude, RMS (tracking)"),
                ("rms_image_px", "px", "image-plane error (Kalman vs desired), RMS"),
                ("altitude_settle_s", "s", "climb within 0.1 m of the search altitude"),
                ("max_abs_u1", "m/s^2", "largest |u1|"),
                ("max_tilt_deg", "deg", "largest tilt"),
                ("vision_rms_px", "px", "Kalman estimate vs true projection, RMS"),
                ("detection_rate_in_view", "", "frames detected while in view"),
                ("frames", "", "camera frames delivered"),
                ("sim_s", "s", "simulated time"),
                ("flight_s", "s", "flight time of the estimates (radio)"),
                ("wall_s", "s", "wall time"),
                ("realtime_factor", "x", "faster than real time"),
                ("radio_frames_sent", "", "frames the radio wrote (hil)"),
                ("radio_errors", "", "radio write errors and port losses (hil)"),
                ("card_outputs", "", "frames the card applied, and its own neutrals (hil)"))


def _summary(name: str, metrics: dict) -> str:
    lines = [f"scenario {name}: mission {metrics['phase']} ({metrics['phase_detail']})"]
    for key, unit, what in SUMMARY_KEYS:
        if key.startswith(("radio_", "card_", "estimate_", "flight_")) and key not in metrics:
            continue
        v = metrics.get(key)
        text = "n/a" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))
        lines.append(f"  {key:<24} {text:>12} {unit:<6} {what}")
    return "\n".join(lines)


def _report(out: Path, metrics: dict) -> None:
    """The figures and index.html of a flight, in DIR/report (a note when there is no plan)."""
    from flatnav_app.flight_plots import PlotError, plot_flight, write_report

    print("writing the report (figures from the recording) ...", file=sys.stderr, flush=True)
    try:
        figures = plot_flight(out / "flight.mcap", out / "report")
    except PlotError as exc:
        print(f"no report: {exc}", file=sys.stderr)
        return
    print(f"wrote {write_report(out / 'flight.mcap', out / 'report', figures, metrics)}")


def _with_state(cfg: Config, state: str | None, sensors: str | None) -> Config:
    """The scenario's config with ``--state`` and ``--sensors`` applied: flying on the estimate
    turns the sim's IMU and altimeter on unless ``--sensors`` says otherwise."""
    import msgspec

    if state is not None:
        cfg = msgspec.structs.replace(cfg, control=msgspec.structs.replace(cfg.control,
                                                                           state=state))
        if state == "estimate" and sensors is None:
            sensors = "imu,altimeter"
    if sensors is not None:
        names = set() if sensors == "none" else set(sensors.split(","))
        if names - {"imu", "altimeter"}:
            raise ConfigError(f"--sensors {sensors}: expected none, or imu and/or altimeter "
                              "separated by commas")
        cfg = msgspec.structs.replace(cfg, sensors=msgspec.structs.replace(
            cfg.sensors, imu="imu" in names, altimeter="altimeter" in names))
    return cfg


# what ``flatnav run`` writes into its --out folder (the launcher appends to the logs, so a
# restarted service's log goes on): a folder holding any of them holds a flight
FLIGHT_FILES = ("flight.mcap", "flight.part*.mcap", "flight*.journal", "metrics.json", "*.log",
                "scenario.json", "truth-metrics.json", "report", "plots")


def _fresh_out(out: Path, force: bool) -> str | None:
    """Why ``out`` cannot take a new flight (None: it can). A folder holding an earlier
    flight is refused: its logs would be appended to and its recording parts mixed with the
    new ones. With ``force`` the earlier flight's files are removed first (nothing else)."""
    import shutil

    old = sorted({p for pattern in FLIGHT_FILES for p in out.glob(pattern)}) \
        if out.is_dir() else []
    if not old:
        return None
    if not force:
        names = ", ".join(p.name for p in old[:4]) + (", ..." if len(old) > 4 else "")
        return (f"--out {out} holds a flight ({names}): give another --out, or --force to "
                "replace it")
    for p in old:
        shutil.rmtree(p) if p.is_dir() else p.unlink()
    return None


def cmd_run(args) -> int:
    from services.scenarios import load_scenario, scenario_path

    name, cfg = load_scenario(args.scenario)
    scenario = str(scenario_path(args.scenario))
    out = Path(args.out)
    if args.seed is not None:   # run K of a campaign (flatnav sweep)
        from flatnav.campaign import perturbed

        cfg, draws = perturbed(cfg, args.seed)
        print(f"seed {args.seed}: " + ", ".join(
            f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}" for k, v in draws.items()),
            file=sys.stderr)
    if args.state is not None or args.sensors is not None:
        cfg = _with_state(cfg, args.state, args.sensors)
    if args.endpoint == "radio":
        from flatnav_app.radio_endpoint import refusal

        why = refusal(args, cfg)
        if why:
            return _fail(why)
    elif args.port or args.camera:
        return _fail("--port and --camera are for --endpoint radio")
    if args.live is not None and args.inproc:
        return _fail("--live serves the bus to Foxglove from a service: drop --inproc")
    if args.endpoint == "hil" and args.inproc:
        return _fail("--endpoint hil runs a real serial link between processes: drop --inproc")
    why = _fresh_out(out, args.force)
    if why:
        return _fail(why)
    if args.seed is not None or args.state is not None or args.sensors is not None:
        from flatnav.config import config_to_dict

        out.mkdir(parents=True, exist_ok=True)
        scenario = str((out / "scenario.json").resolve())   # the config the services load
        Path(scenario).write_text(json.dumps(config_to_dict(cfg), indent=1) + "\n")
    if args.inproc:
        if args.realtime:
            return _fail("--realtime runs the services on Zenoh: drop --inproc")
        from services.inproc import run_inproc

        print(f"scenario {name}: flying in one process on the in-process bus, lockstep",
              file=sys.stderr)
        metrics = run_inproc(cfg, out, progress=not args.quiet)
    else:
        from services.launcher import LaunchError, run_zenoh

        from services.manifest import load_flight

        flight = load_flight(os.environ.get("FLATNAV_MANIFEST"), args.endpoint,
                             args.live is not None)
        wall = args.realtime or flight.endpoints[args.endpoint].wall_time
        mode = "real time" if wall else "lockstep"
        services = flight.names
        print(f"scenario {name}: flying {len(services)} services on Zenoh, {mode} "
              f"(logs in {out}/<service>.log)", file=sys.stderr)
        try:
            metrics = run_zenoh(cfg, scenario, out, args.realtime,
                                progress=not args.quiet, endpoint=args.endpoint,
                                live_port=args.live, port=args.port, camera=args.camera)
        except LaunchError as exc:
            return _fail(f"the flight failed: {exc}", EXIT_FAILED)
    print(_summary(name, metrics))
    print(f"wrote {out / 'flight.mcap'} and {out / 'metrics.json'}")
    if not args.no_report:
        _report(out, metrics)
    ended = f" ({metrics['ended_by']})" if metrics.get("ended_by") else ""
    return EXIT_OK if metrics["phase"] == "done" else _fail(
        f"mission ended{ended} in phase {metrics['phase']}: {metrics['phase_detail']}",
        EXIT_INFEASIBLE)


def cmd_watch(args) -> int:
    from flatnav_app.watch import WatchError, watch
    from services.manifest import load_flight
    from services.scenarios import load_scenario
    from services.zenoh_bus import ZenohConfigError

    name, cfg = load_scenario(args.scenario)
    manifest = load_flight(os.environ.get("FLATNAV_MANIFEST"), args.endpoint)
    print(f"scenario {name}: watching the {len(manifest.names)} services on "
          f"{os.environ.get('ZENOH_CONNECT') or os.environ.get('ZENOH_CONFIG') or '-'}",
          file=sys.stderr, flush=True)
    timeout = {} if args.startup_timeout is None else {"startup_timeout_s": args.startup_timeout}
    try:
        metrics = watch(cfg, manifest, os.environ, progress=not args.quiet, **timeout)
    except ZenohConfigError as exc:
        return _fail(str(exc))
    except WatchError as exc:
        return _fail(f"the flight failed: {exc}", EXIT_FAILED)
    if metrics["watch_joined_at_s"] is not None:
        print(f"flatnav: warning: joined the flight at t = {metrics['watch_joined_at_s']:.3f} s: "
              "the summary covers what followed", file=sys.stderr)
    print(_summary(name, metrics), flush=True)
    return EXIT_OK if metrics["phase"] == "done" else _fail(
        f"mission ended in phase {metrics['phase']}: {metrics['phase_detail']}", EXIT_INFEASIBLE)


def cmd_phantom(args) -> int:
    import signal
    import threading

    from flatnav_app.phantom import run_phantom
    from services.scenarios import load_scenario

    if args.compare:
        from flatnav_app.phantom import SUGGESTED_WHY, CompareError, truth_metrics
        try:
            metrics = truth_metrics(Path(args.compare), Path(args.out))
        except CompareError as exc:
            return _fail(str(exc))
        out = Path(args.compare) / "truth-metrics.json"
        out.write_text(json.dumps(metrics, indent=2) + "\n")
        print(_summary(f"{args.compare} against the phantom's truth", metrics))
        link, video = metrics["command_delay_s"], metrics["video_latency_s"]
        if link is not None:
            print(f"  command -> vehicle {link * 1e3:.1f} ms on the flight's clock")
        if video is not None:
            print(f"  render -> capture stamp {video * 1e3:.1f} ms (the video's latency)")
        offset, lag = metrics["estimator_clock_offset_s"], metrics["command_arrival_lag_s"]
        if offset is not None and lag is not None:
            rest = metrics["command_arrival_to_card_s"]
            print(f"  of the command's: the estimator's clock {offset * 1e3:.1f} ms behind the "
                  f"camera's, stamp -> its arrival there {lag * 1e3:.1f} ms"
                  + (f", then -> card {rest * 1e3:.1f} ms" if rest is not None else ""))
        for key, value in metrics["suggested"].items():
            print(f"  {key} = {value:.3f} (suggested: {SUGGESTED_WHY[key]})")
        print(f"wrote {out}")
        return EXIT_OK
    _, cfg = load_scenario(args.scenario)
    if args.duration is not None and args.duration <= 0:
        return _fail("--duration must be > 0 s")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    summary = run_phantom(cfg, Path(args.out), args.port, args.camera_port, args.duration, stop)
    return _fail("the phantom's state diverged", EXIT_FAILED) if summary["diverged"] else EXIT_OK


def cmd_replay(args) -> int:
    from services.replay import ReplayError, replay

    if not Path(args.log).is_file():
        return _fail(f"{args.log}: no such recording")
    cfg = None
    if args.scenario:
        from services.scenarios import load_scenario
        _, cfg = load_scenario(args.scenario)
    try:
        result = replay(args.log, args.service, cfg, args.tol, args.transport)
    except ReplayError as exc:
        return _fail(str(exc))
    print(result.summary())
    return EXIT_OK if result.ok else EXIT_MISMATCH


def cmd_play(args) -> int:
    import secrets
    import signal
    import threading

    from flatnav.playback import PlayError, PlayOptions
    import tempfile

    from services.play import Keys, Status, open_recording, play, prepare, recorded_scenario
    from services.zenoh_bus import ZenohConfigError

    topics = None if args.topics is None else tuple(t for t in args.topics.split(",") if t)
    options = PlayOptions(rate=args.rate, max_speed=args.max, start_s=args.start,
                          end_s=args.end, topics=topics, loop=args.loop)
    prefix = args.prefix or f"play/{secrets.token_hex(4)}"
    try:
        log = open_recording(args.log)
        sends = prepare(log, options, os.environ)
    except (PlayError, ZenohConfigError) as exc:
        return _fail(str(exc))
    live_dir = tempfile.TemporaryDirectory(prefix="flatnav-play-") if args.live else None
    try:
        live = None if live_dir is None else (
            recorded_scenario(log, Path(live_dir.name)), args.live,
            Path(live_dir.name) / "foxglove.log", args.live_host)
    except PlayError as exc:
        live_dir.cleanup()
        return _fail(str(exc))
    print(f"playing {args.log} under the key prefix {prefix} on "
          f"{os.environ.get('ZENOH_CONNECT') or os.environ.get('ZENOH_CONFIG')}"
          + (f"; live view on ws://{args.live_host or '127.0.0.1'}:{args.live}"
             if args.live else ""),
          file=sys.stderr, flush=True)
    stop = threading.Event()
    handlers = {sig: signal.signal(sig, lambda *_: stop.set())   # Ctrl-C: a clean end
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with Keys(stop) as keys:   # on a terminal: space pauses, q quits
            sent = play(sends, options, os.environ, prefix, stop, Status(not args.quiet),
                        keys.paused, live)
    except (PlayError, ZenohConfigError) as exc:
        return _fail(str(exc))
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
        if live_dir is not None:
            live_dir.cleanup()
    print(f"{'stopped' if stop.is_set() else 'played'}: {sent} messages under {prefix}")
    return EXIT_OK


def cmd_plot(args) -> int:
    from flatnav_app.flight_plots import PlotError, plot_flight, write_report

    log = Path(args.log)
    if not log.is_file():
        return _fail(f"{args.log}: no such recording")
    out = Path(args.out) if args.out else log.parent / "plots"
    try:
        paths = plot_flight(log, out)
    except PlotError as exc:
        return _fail(str(exc))
    metrics_file = log.parent / "metrics.json"
    metrics = json.loads(metrics_file.read_text()) if metrics_file.is_file() else None
    paths.append(write_report(log, out, paths, metrics))
    for p in paths:
        print(f"wrote {p}")
    return EXIT_OK


def cmd_sweep(args) -> int:
    from flatnav_app.sweep import RunFailed, campaign_of, done_seeds, summary_text, sweep
    from services.scenarios import load_scenario

    if args.resume is not None:
        if args.scenario is not None or args.runs is not None or args.seed is not None:
            return _fail("--resume DIR finishes the campaign recorded in DIR: drop --scenario, "
                         "--runs and --seed")
        out = Path(args.resume)
        record = campaign_of(out)
        if record is None:
            return _fail(f"{out} holds no campaign (no campaign.json) to resume")
        scenario, runs, seed = record["scenario"], record["runs"], record["first_seed"]
    else:
        if args.runs is None:
            return _fail("--runs is required (or --resume DIR)")
        scenario, runs, seed = args.scenario, args.runs, 0 if args.seed is None else args.seed
        out = Path(args.out)
    if runs < 1 or args.jobs < 1:
        return _fail("--runs and --jobs must be at least 1")
    if args.retries is not None and args.retries < 0:
        return _fail("--retries must be at least 0")
    if args.resume is None:
        name, _ = load_scenario(scenario)   # a bad scenario fails here, once
        scenario = scenario or name
        record = campaign_of(out)
        if record is not None and not args.force:
            n = len(done_seeds(out, record["first_seed"], record["runs"]))
            return _fail(f"{out} holds a campaign ({record['scenario']}, {n} of "
                         f"{record['runs']} runs done): --resume {out} finishes it, --force "
                         f"starts anew, or choose another --out")
    try:
        summary = sweep(scenario, runs, args.jobs, seed, out, progress=not args.quiet,
                        retries=args.retries,   # None: RETRIES
                        scheduler=args.scheduler, resume=args.resume is not None)
    except (KeyboardInterrupt, RunFailed) as exc:
        n = len(done_seeds(out, seed, runs))
        why = "interrupted" if isinstance(exc, KeyboardInterrupt) else str(exc)
        return _fail(f"{why}; {n} of {runs} runs done: flatnav sweep --resume {out} flies the "
                     f"other {runs - n}", 130 if isinstance(exc, KeyboardInterrupt) else EXIT_FAILED)
    print(summary_text(summary))
    print(f"wrote {out / 'runs.csv'}, {out / 'summary.json'} and the plots in {out}")
    return EXIT_OK


def cmd_bench(args) -> int:
    from flatnav_app.bench import run_benchmarks

    return run_benchmarks(Path(args.out), args.quick)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flatnav", description="IBVS-flatness quadrotor navigation")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("plan", help="step 1 offline: plan and check a path")
    p.add_argument("--scenario", default=None, help="scenario name or TOML path (default: paper)")
    p.add_argument("--out", default="out", help="output folder (default: out)")
    p.set_defaults(func=cmd_plan)
    r = sub.add_parser("run", help="fly the whole mission")
    r.add_argument("--scenario", default=None, help="scenario name or TOML path (default: paper)")
    r.add_argument("--out", default="out", help="output folder (default: out); one that holds "
                   "a flight is refused unless --force")
    r.add_argument("--force", action="store_true",
                   help="--out holds an earlier flight: remove its files and fly anew")
    r.add_argument("--inproc", action="store_true", help="all nodes in one process, in-process bus")
    r.add_argument("--realtime", action="store_true", help="real time instead of lockstep")
    manifest = load_manifest(os.environ.get("FLATNAV_MANIFEST"), everything=True)
    endpoints = list(manifest.endpoints)
    r.add_argument("--endpoint", choices=endpoints, default=manifest.default_endpoint,
                   help="where the thrust commands go: sim (default), hil (radio -> a "
                        "pseudo-terminal -> the card emulator -> the sim, real time), radio "
                        "(the real Phantom: needs --port and --camera)")
    r.add_argument("--state", choices=("truth", "estimate"), default=None,
                   help="the state control flies on (default: the scenario's control.state); "
                        "estimate turns the sim's IMU and altimeter on")
    r.add_argument("--sensors", default=None,
                   help="the sim's emulated sensors: none, imu, altimeter or imu,altimeter "
                        "(default: the scenario's; imu,altimeter with --state estimate)")
    r.add_argument("--port", default=None,
                   help="--endpoint radio: pyserial URL of the radio link (/dev/rfcomm0)")
    r.add_argument("--camera", default=None,
                   help="--endpoint radio: the video source (device index, file or URL)")
    r.add_argument("--quiet", action="store_true", help="no progress lines")
    r.add_argument("--live", nargs="?", type=int, const=LIVE_PORT, default=None, metavar="PORT",
                   help=f"serve the flight to Foxglove as it flies, on ws://127.0.0.1:PORT "
                        f"(default {LIVE_PORT}; 0: a free port, named in foxglove.log)")
    r.add_argument("--no-report", action="store_true",
                   help="do not draw the figures and DIR/report/index.html at the end")
    r.add_argument("--seed", type=int, default=None,
                   help="fly run SEED of a campaign: the scenario with that seed's random "
                        "disturbances (flatnav sweep)")
    r.set_defaults(func=cmd_run)
    w = sub.add_parser("watch", help="follow a flight run elsewhere (docker compose, several "
                                     "hosts) on the router of ZENOH_CONNECT, to its end")
    w.add_argument("--scenario", default=None, help="scenario name or TOML path (default: paper)")
    w.add_argument("--endpoint", choices=endpoints, default=manifest.default_endpoint,
                   help="the endpoint flown: which nodes to wait for (default: sim)")
    w.add_argument("--startup-timeout", type=float, default=None,
                   help="seconds for every service to come up (default: 180)")
    w.add_argument("--quiet", action="store_true", help="no progress lines")
    w.set_defaults(func=cmd_watch)
    sw = sub.add_parser("sweep", help="Monte-Carlo campaign: N in-process missions with "
                                      "random disturbances")
    sw.add_argument("--scenario", default=None, help="scenario name or TOML path (default: paper)")
    sw.add_argument("--runs", type=int, default=None, help="number of runs (required unless "
                    "--resume)")
    sw.add_argument("--jobs", type=int, default=2,
                    help="worker processes of the embedded Dask LocalCluster (default 2)")
    sw.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                    help="run on the running Dask cluster of this scheduler (dask scheduler, "
                         "dask worker: docs/campaigns.md) instead of an embedded one")
    sw.add_argument("--retries", type=int, default=None,
                    help="a run whose worker died, or that raised, is flown again up to this "
                         "often (default 3: RETRIES in flatnav_app/sweep.py)")
    sw.add_argument("--seed", type=int, default=None,
                    help="seed of the first run; run i has seed SEED + i (default 0)")
    sw.add_argument("--out", default="sweep", help="output folder (default: sweep); one that "
                    "holds a campaign is refused unless --force or --resume")
    sw.add_argument("--force", action="store_true",
                    help="--out holds an earlier campaign: drop its runs and start anew")
    sw.add_argument("--resume", default=None, metavar="DIR",
                    help="finish the interrupted campaign in DIR: fly only the seeds without "
                         "a result in DIR/runs (its scenario, runs and seeds are DIR's)")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.set_defaults(func=cmd_sweep)
    ph = sub.add_parser("phantom", help="a stand-in for the Phantom beyond the radio: the "
                                        "card's firmware, eq. 1 and the camera's stream, for "
                                        "flying --endpoint radio without hardware")
    ph.add_argument("--scenario", default=None,
                    help="vehicle, target and ground (default: paper)")
    ph.add_argument("--port", default=None,
                    help="pyserial URL of the link (default: a new pseudo-terminal, printed)")
    ph.add_argument("--camera-port", type=int, default=0,
                    help="the camera stream's HTTP port on 127.0.0.1 (default 0: a free one, "
                         "printed)")
    ph.add_argument("--duration", type=float, default=None,
                    help="stop after this many seconds (default: at SIGINT/SIGTERM)")
    ph.add_argument("--out", default="phantom", help="the truth's folder (default: phantom)")
    ph.add_argument("--compare", default=None, metavar="FLIGHT",
                    help="do not fly: measure the radio flight in FLIGHT (its --out) against "
                         "the truth in --out, to FLIGHT/truth-metrics.json")
    ph.set_defaults(func=cmd_phantom)
    rp = sub.add_parser("replay", help="feed a recording to a fresh service, compare its outputs")
    rp.add_argument("log", help="the MCAP recording")
    rp.add_argument("--service", required=True, choices=load_manifest().replayable())
    rp.add_argument("--scenario", default=None,
                    help="config to use (default: the one stored in the recording)")
    rp.add_argument("--transport", choices=("inproc", "zenoh"), default="inproc",
                    help="inproc: the node in this process (default); zenoh: the service as "
                         "its own process on a private loopback router")
    rp.add_argument("--tol", type=float, default=1e-9,
                    help="absolute and relative tolerance on numbers (default 1e-9; 0: equal)")
    rp.set_defaults(func=cmd_replay)
    pb = sub.add_parser("play", help="publish a recording's bus messages on the router of "
                                     "ZENOH_CONNECT, on their recorded timing")
    pb.add_argument("log", help="the MCAP recording")
    speed = pb.add_mutually_exclusive_group()
    speed.add_argument("--rate", type=float, default=1.0,
                       help="times the recorded pace (default 1.0; 2: twice as fast)")
    speed.add_argument("--max", action="store_true",
                       help="as fast as possible, in recorded order")
    pb.add_argument("--start", type=float, default=0.0, metavar="S",
                    help="from S s of flight time (from the recording's first message)")
    pb.add_argument("--end", type=float, default=None, metavar="S",
                    help="to S s of flight time (default: the recording's end)")
    pb.add_argument("--topics", default=None, metavar="T1,T2",
                    help="topic keys after the prefix, e.g. sim/camera,sim/altimeter "
                         "(default: every recorded bus topic)")
    pb.add_argument("--loop", action="store_true", help="start again at the end, until stopped")
    pb.add_argument("--prefix", default=None,
                    help="the key prefix to publish under (default: play/<random>)")
    pb.add_argument("--live", nargs="?", type=int, const=LIVE_PORT, default=None,
                    metavar="PORT", help="show it in Foxglove as flatnav run --live does: "
                    f"the WebSocket on PORT (default {LIVE_PORT})")
    pb.add_argument("--live-host", default=None, metavar="HOST",
                    help="the address the live view listens on (default 127.0.0.1; in a "
                         "container 0.0.0.0, as docker compose's replay profile does)")
    pb.add_argument("--quiet", action="store_true", help="no status line")
    pb.set_defaults(func=cmd_play)
    pl = sub.add_parser("plot", help="the paper's figures from a recording")
    pl.add_argument("log", help="the MCAP recording")
    pl.add_argument("--out", default=None, help="output folder (default: plots/ beside LOG)")
    pl.set_defaults(func=cmd_plot)
    b = sub.add_parser("bench", help="benchmark suite")
    b.add_argument("--out", default="docs/benchmarks.json", help="JSON file for the figures")
    b.add_argument("--quick", action="store_true", help="fewer repetitions")
    b.set_defaults(func=cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, ManifestError) as exc:
        return _fail(str(exc))
    except (ValueError, OSError) as exc:
        return _fail(str(exc))
    except KeyboardInterrupt:
        return _fail("interrupted", 130)


if __name__ == "__main__":
    sys.exit(main())
