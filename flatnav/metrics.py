"""Flight metrics from recorded messages (docs/conventions.md, the command line: ``metrics.json``).

Pure: takes the decoded messages per topic (as read back from ``flight.mcap``)
and returns numbers. Windows:

- Cartesian tracking (``rms_xy_m``, ``max_xy_m``, ``final_xy_m``, ``rms_z_m``): state
  against the *planned* path, ``planner/plan``'s reference sampled as the controller samples
  it (flatnav/reference.py), from the plan's t_i to the end: a recovery that moves the
  commanded reference (flatnav/rejoin.py) does not count as tracking.
- Recovery after each scheduled command gap (``gaps``, ``faults.command_gaps`` inside the
  tracked window): the error at the return (the first state at or after the gap's end),
  its largest growth beyond that value until the next gap or the end (``growth_m``), and
  ``recovery_s``, how long after the return the error is within ``RECOVERED_M`` for good
  (None: never); ``gap_max_growth_m`` and ``gap_max_recovery_s`` are the worst.
- Image-plane tracking (``rms_image_px``, ``max_image_px``): the Kalman estimate
  against the desired image path at frame times between t_i and t_f, and only
  while the altitude reference is constant (docs/errata.md #6).
- Vision (``vision_rms_px``): the Kalman estimate against ``sim/target_truth``.
- The plan's target (``plan_target_m``): the ground point the planner aimed the virtual
  robot at (``planner/plan``'s ``target_xy``, from vision's detection) against the true
  target (``target.xy``): metres when the plan was made from a wrong blob.
- State estimate (``estimate_*``, when ``state/estimate`` was recorded): the estimate against
  ``sim/state`` of the same time (``estimate_rms_xy_m``, ``estimate_max_xy_m``,
  ``estimate_rms_z_m``), and the estimate against the reference (``estimate_track_rms_xy_m``:
  the error control sees), from t_i to the end; ``estimate_invalid`` counts the estimates
  not ``valid`` over the whole flight.

Without ``sim/state`` (the radio endpoint: the real Phantom, no simulator) every figure that
compares with the truth is None (n/a), ``sim_s`` too, and ``flight_s`` is the time the
estimates covered.
"""

from __future__ import annotations

import math

import numpy as np

from flatnav.config import Config
from flatnav.reference import ReferenceTrajectory
from flatnav.messages import (CAMERA_IMAGE, CARD_OUTPUT, CONTROL_COMMAND, MISSION_STATUS,
                              PLANNER_PLAN, RADIO_STATUS, SIM_CAMERA, SIM_STATE,
                              SIM_TARGET_TRUTH, STATE_ESTIMATE, VISION_TARGET)


def _rms(a) -> float | None:
    a = np.asarray(a, float)
    return float(np.sqrt(np.mean(a * a))) if a.size else None


def _max(a) -> float | None:
    a = np.asarray(a, float)
    return float(a.max()) if a.size else None


def _longest_run(flags) -> int:
    best = run = 0
    for f in flags:
        run = run + 1 if f else 0
        best = max(best, run)
    return best


def altitude_settle_s(states: list, altitude: float, until: float, tol: float = 0.1):
    """First time after which |z - altitude| <= tol holds up to ``until``."""
    settle = None
    for s in states:
        if s.t > until:
            break
        if abs(s.z - altitude) <= tol:
            settle = s.t if settle is None else settle
        else:
            settle = None
    return settle


RECOVERED_M = 0.05   # back on the path: within this of it


def gap_recovery(cfg: Config, times: list[float], errs: list[float]) -> dict:
    """Recovery after each command gap that ends inside ``times`` (module docstring)."""
    ends = sorted(g.start_s + g.duration_s for g in cfg.faults.command_gaps)
    starts = sorted(g.start_s for g in cfg.faults.command_gaps)
    gaps = []
    for end in ends:
        nxt = next((s for s in starts if s >= end), math.inf)
        window = [(t, e) for t, e in zip(times, errs) if end <= t < nxt]
        if not window:
            continue
        at_return = window[0][1]
        out = [t for t, e in window if e > RECOVERED_M]
        recovered = (0.0 if not out else None if out[-1] == window[-1][0]
                     else round(out[-1] - end + 1.0 / cfg.control.rate_hz, 6))
        gaps.append({"return_t": window[0][0], "return_xy_m": at_return,
                     "max_xy_m": max(e for _, e in window),
                     "growth_m": max(e for _, e in window) - at_return,
                     "recovery_s": recovered})
    if not gaps:
        return {}
    recoveries = [g["recovery_s"] for g in gaps]
    return {"gaps": gaps, "gap_max_growth_m": max(g["growth_m"] for g in gaps),
            "gap_max_recovery_s": None if None in recoveries else max(recoveries)}


def _link_metrics(radio: list, cards: list) -> dict:
    """The radio link of a hardware-in-the-loop flight (empty on the sim endpoint)."""
    if not radio and not cards:
        return {}
    last = radio[-1] if radio else None
    latencies = [r.latency_ms for r in radio if r.latency_ms is not None]
    return {"radio_frames_sent": last.frames_sent if last else None,
            "radio_errors": last.errors if last else None,
            "radio_rejected_commands": last.rejected if last else None,
            "radio_reconnects": last.reconnects if last else None,
            "radio_latency_ms_max": _max(latencies),
            "card_outputs": len(cards),
            "card_failsafe_outputs": sum(1 for c in cards if c.failsafe)}


def _estimate_metrics(estimates: list, states: list, ref_at: dict, track_start: float) -> dict:
    if not estimates:
        return {}
    truth_at = {s.t: s for s in states}
    pairs = [(e, truth_at[e.t]) for e in estimates if e.t >= track_start and e.t in truth_at]
    xy = [math.hypot(e.x - s.x, e.y - s.y) for e, s in pairs]
    track = [math.hypot(e.x - ref_at[e.t].x, e.y - ref_at[e.t].y) for e, _ in pairs
             if e.t in ref_at]
    return {"estimate_rms_xy_m": _rms(xy), "estimate_max_xy_m": _max(xy),
            "estimate_rms_z_m": _rms([e.z - s.z for e, s in pairs]),
            "estimate_track_rms_xy_m": _rms(track),
            "estimate_invalid": sum(1 for e in estimates if not e.valid)}


def compute_metrics(cfg: Config, msgs: dict[str, list], wall_s: float) -> dict:
    """``msgs``: decoded messages per topic key (after the prefix), in recorded order."""
    states, commands = msgs.get(SIM_STATE.key, []), msgs.get(CONTROL_COMMAND.key, [])
    targets, truth = msgs.get(VISION_TARGET.key, []), msgs.get(SIM_TARGET_TRUTH.key, [])
    plans, statuses = msgs.get(PLANNER_PLAN.key, []), msgs.get(MISSION_STATUS.key, [])
    frames = msgs.get(SIM_CAMERA.key) or msgs.get(CAMERA_IMAGE.key, [])   # rendered, or real
    plan = plans[0] if plans else None
    estimates = msgs.get(STATE_ESTIMATE.key, [])
    hardware = not states and bool(estimates)   # no simulator: nothing to compare with
    out: dict = {"sim_s": None if hardware else states[-1].t if states else 0.0,
                 "wall_s": round(wall_s, 3)}
    if hardware:
        out["flight_s"] = estimates[-1].t
    out["realtime_factor"] = (round(out["sim_s"] / wall_s, 1) if wall_s > 0 and not hardware
                              else None)
    out["phase"] = statuses[-1].phase if statuses else None
    out["phase_detail"] = statuses[-1].detail if statuses else None
    out["feasible"] = plan.feasible if plan else None
    out["robot"] = plan.virtual_robot.kind if plan else None   # planner.robot = auto may switch

    ref_at = {c.t: c.ref for c in commands}
    feasible = plan is not None and plan.feasible
    track_start, track_end = plan.virtual_robot.path_window if feasible else (math.inf, math.inf)
    tracked = [s for s in states if s.t >= track_start]
    planned = ReferenceTrajectory.from_plan_message(plan) if tracked else None
    refs = [planned.sample(s.t) for s in tracked]
    errs = [math.hypot(s.x - r.x[0], s.y - r.y[0]) for s, r in zip(tracked, refs)]
    out["rms_xy_m"], out["max_xy_m"] = _rms(errs), _max(errs)
    out["final_xy_m"] = errs[-1] if errs else None
    out["rms_z_m"] = _rms([abs(s.z - r.z[0]) for s, r in zip(tracked, refs)])
    out.update(gap_recovery(cfg, [s.t for s in tracked], errs))

    img_errs = []
    if feasible:
        ref = plan.reference
        t_ref, z_ref = np.array(ref.t, float), np.array(ref.z, float)
        ip = plan.image_path
        t_img, u_img, v_img = (np.array(a, float) for a in (ip.t, ip.u, ip.v))
        for m in targets:
            t = m.t
            if not (track_start <= t <= track_end) or m.est_u is None:
                continue
            if abs(np.interp(t, t_ref, z_ref) - z_ref[0]) > 1e-6:
                continue  # descending: the image path is not kept (errata 6)
            img_errs.append(math.hypot(m.est_u - np.interp(t, t_img, u_img),
                                       m.est_v - np.interp(t, t_img, v_img)))
    out["rms_image_px"], out["max_image_px"] = _rms(img_errs), _max(img_errs)

    until = track_start if math.isfinite(track_start) else out["sim_s"]
    out["altitude_settle_s"] = altitude_settle_s(states, cfg.mission.altitude_m, until)
    out["max_abs_u1"] = _max([abs(c.u[0]) for c in commands])
    out["min_thrust_n"] = float(min(min(c.thrust) for c in commands)) if commands else None
    out["saturated_commands"] = sum(1 for c in commands if c.saturated)
    out["failsafe_commands"] = sum(1 for c in commands if c.mode == "failsafe")
    out["max_tilt_deg"] = _max([math.degrees(math.acos(min(1.0, math.cos(s.roll) *
                                                        math.cos(s.pitch)))) for s in states])
    # how far from the target the vehicle ever was (a flyaway shows here even when the
    # mission aborted before any plan, where no tracking error is measured)
    tx, ty = cfg.target.xy
    out["max_range_m"] = _max([math.hypot(s.x - tx, s.y - ty) for s in states])
    # the plan's target against the true one: a plan made from a wrong blob (clutter, the
    # drone's shadow) is flown as well as any, to the wrong place
    out["plan_target_m"] = (math.hypot(plan.virtual_robot.target_xy[0] - tx,
                                       plan.virtual_robot.target_xy[1] - ty)
                            if plan is not None and states else None)

    truth_at = {m.t: m for m in truth}
    vis_errs = [math.hypot(m.est_u - truth_at[m.t].u, m.est_v - truth_at[m.t].v)
                for m in targets if m.est_u is not None and m.t in truth_at
                and truth_at[m.t].visible]
    out["vision_rms_px"], out["vision_max_px"] = _rms(vis_errs), _max(vis_errs)
    # the Kalman estimate alone: frames delivered without a detection (corrupted, missed)
    bridged = [math.hypot(m.est_u - truth_at[m.t].u, m.est_v - truth_at[m.t].v)
               for m in targets if not m.detected and m.est_u is not None
               and m.t in truth_at and truth_at[m.t].visible]
    out["vision_undetected_frames"] = len(bridged)
    out["vision_undetected_max_px"] = _max(bridged)
    out["frames"] = len(frames)
    out["detections"] = sum(1 for m in targets if m.detected)
    detected_at = {m.t: m.detected for m in targets}
    frame_times = [f.time_s() for f in frames]
    in_view = [t for t in frame_times if t in truth_at and truth_at[t].visible]
    out["frames_in_view"] = len(in_view)
    out["detection_rate_in_view"] = (sum(1 for t in in_view if detected_at.get(t)) / len(in_view)
                                     if in_view else None)
    # consecutive frames (delivered or not) without a detection, once tracking has started
    first = next((m.t for m in targets if m.detected), None)
    flags = [not detected_at.get(m.t, False) for m in truth if first is not None
             and m.t >= first and m.visible]
    out["max_missed_run_frames"] = _longest_run(flags)
    # the same while the plan is flown (t_i to the end): what a campaign's success counts
    out["max_missed_run_tracking_frames"] = _longest_run(
        [not detected_at.get(m.t, False) for m in truth if m.t >= track_start and m.visible])
    out["out_of_view_frames_after_plan"] = sum(1 for m in truth if m.t >= track_start
                                               and not m.visible)

    out.update(_estimate_metrics(estimates, states, ref_at, track_start))
    out.update(_link_metrics(msgs.get(RADIO_STATUS.key, []), msgs.get(CARD_OUTPUT.key, [])))
    if states:
        s = states[-1]
        out["final_altitude_m"] = s.z
        out["final_target_xy_m"] = math.hypot(s.x - cfg.target.xy[0], s.y - cfg.target.xy[1])
    return out
