"""``flatnav plot LOG.mcap``: the paper's figures from any recording (matplotlib, Agg).

- Fig. 5: the desired image path, and its u, v position and velocity over time;
- Fig. 6: desired against performed image path (the Kalman estimate), and the x, y, psi
  references;
- Fig. 7: desired against performed altitude, and u1;
- Fig. 8: x, y, psi desired against performed; u2, u3, u4; roll and pitch;
- Fig. 11: desired against performed image trajectory, u(t) and v(t);
- a strip of camera frames drawn like Fig. 10: zone of interest in red (the tracker's,
  rebuilt from its checkpoint before the frame), detection in green, Kalman estimate as a
  yellow square, desired path as a yellow curve.

:func:`write_report` puts them in a static ``index.html`` with the metrics and the
mission's phases. The reference is what control published with each command; "performed" is the sim's
state, and in the image the vision estimate, as the metrics measure them.
"""

from __future__ import annotations

import html
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flatnav.config import config_from_dict  # noqa: E402
from flatnav.messages import (CONTROL_COMMAND, MISSION_STATUS, PLANNER_PLAN, SIM_CAMERA,  # noqa: E402
                              SIM_STATE, VISION_TARGET, VISION_TRACK)
from services.foxglove.convert import zone_of_interest  # noqa: E402
from services.mcap_log import load_messages, read_log, recorded_config  # noqa: E402

STRIP_FRAMES = 6   # camera frames in the strip, evenly spread over the tracked path
DPI = 90


class PlotError(ValueError):
    """A recording the figures cannot be drawn from."""


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _series(msgs, *fields):
    return [np.array([getattr(m, f) for m in msgs], float) for f in fields]


def _image_axes(ax, cam):
    ax.add_patch(plt.Rectangle((0, 0), cam.width, cam.height, fill=False, color="gray"))
    ax.set_xlim(-20, cam.width + 20)
    ax.set_ylim(cam.height + 20, -40)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")


def _phases(ax, statuses):
    for s in statuses:
        ax.axvline(s.t, color="0.8", lw=0.8, zorder=0)


def plot_flight(log_path: str | Path, out: str | Path) -> list[Path]:
    """Every figure of the recording at ``log_path`` as a PNG in ``out``; their paths."""
    log = read_log(log_path)
    meta = recorded_config(log)
    if meta is None:
        raise PlotError(f"{log_path}: no flatnav.config metadata (not a flatnav recording)")
    cfg, prefix = config_from_dict(meta[0]), meta[1]
    msgs = load_messages(log, prefix)
    plans = [p for p in msgs.get(PLANNER_PLAN.key, []) if p.feasible]
    if not plans or not msgs.get(SIM_STATE.key):
        raise PlotError(f"{log_path}: no feasible plan or no state recorded: nothing to compare")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plan, cam = plans[0], cfg.camera
    states, commands = msgs[SIM_STATE.key], msgs.get(CONTROL_COMMAND.key, [])
    targets = [m for m in msgs.get(VISION_TARGET.key, []) if m.est_u is not None]
    statuses = msgs.get(MISSION_STATUS.key, [])
    t_i, t_f = plan.virtual_robot.path_window
    ip = plan.image_path
    t_path, u_path, v_path = (np.array(a, float) for a in (ip.t, ip.u, ip.v))
    in_path = [m for m in targets if t_i <= m.t <= t_f]
    paths = []

    # Fig. 5: the desired image path
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    axes[0].plot(u_path, v_path, "k-", lw=2)
    _image_axes(axes[0], cam)
    axes[0].set_title("Fig. 5: desired image path")
    for k, (label, a) in enumerate((("u", u_path), ("v", v_path))):
        axes[1].plot(t_path, a, label=f"{label} [px]")
        axes[2].plot(t_path, np.gradient(a, t_path), label=f"{label}' [px/s]")
    for ax in axes[1:]:
        ax.set_xlabel("t [s]")
        ax.legend(fontsize=8)
        ax.grid(True, alpha=0.3)
    paths.append(_save(fig, out / "fig5_image_path.png"))

    # Fig. 6: desired against performed image path; the Cartesian references
    ref = plan.reference
    t_ref = np.array(ref.t, float)
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    ax = axes[0, 0]
    ax.plot(u_path, v_path, "k-", lw=2, label="desired")
    if in_path:
        ax.plot(*_series(in_path, "est_u", "est_v"), "r--", lw=1.2, label="performed (Kalman)")
    _image_axes(ax, cam)
    ax.legend(fontsize=8)
    ax.set_title("Fig. 6: image path")
    for ax, key, label in ((axes[0, 1], "x", "x_d [m]"), (axes[1, 0], "y", "y_d [m]"),
                           (axes[1, 1], "yaw", "psi_d [deg]")):
        values = np.array(getattr(ref, key), float)
        ax.plot(t_ref, np.degrees(values) if key == "yaw" else values, "k-")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    paths.append(_save(fig, out / "fig6_references.png"))

    # Fig. 7: altitude and u1
    t_s, z = _series(states, "t", "z")
    t_c = np.array([c.t for c in commands], float)
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    axes[0].plot(t_s, z, "r-", label="performed")
    axes[0].plot(t_c, [c.ref.z for c in commands], "k--", label="desired")
    axes[0].set_ylabel("z [m]")
    axes[0].legend(fontsize=8)
    axes[1].plot(t_c, [c.u[0] for c in commands], "b-")
    axes[1].axhline(cfg.control.u1_max, color="r", lw=0.8, ls=":")
    axes[1].set_ylabel("u1 [m/s^2]")
    axes[1].set_xlabel("t [s]")
    for ax in axes:
        _phases(ax, statuses)
        ax.grid(True, alpha=0.3)
    axes[0].set_title("Fig. 7: altitude and thrust")
    paths.append(_save(fig, out / "fig7_altitude.png"))

    # Fig. 8: x, y, psi; u2..u4; roll and pitch
    fig, axes = plt.subplots(3, 2, figsize=(12, 9), sharex=True)
    for row, (key, label) in enumerate((("x", "x [m]"), ("y", "y [m]"), ("yaw", "psi [deg]"))):
        scale = math.degrees(1.0) if key == "yaw" else 1.0
        ax = axes[row, 0]
        ax.plot(t_s, scale * np.array([getattr(s, key) for s in states]), "r-", label="performed")
        ax.plot(t_c, [scale * getattr(c.ref, key) for c in commands], "k--", label="desired")
        ax.set_ylabel(label)
        ax.legend(fontsize=8)
    for k, name in ((1, "u2"), (2, "u3"), (3, "u4")):
        axes[0, 1].plot(t_c, [c.u[k] for c in commands], label=f"{name} [rad/s^2]")
    axes[0, 1].legend(fontsize=8)
    axes[1, 1].plot(t_s, np.degrees([s.roll for s in states]), label="roll phi [deg]")
    axes[1, 1].plot(t_s, np.degrees([s.pitch for s in states]), label="pitch theta [deg]")
    axes[1, 1].legend(fontsize=8)
    ref_at = {c.t: c.ref for c in commands}
    err = [(s.t, math.hypot(s.x - ref_at[s.t].x, s.y - ref_at[s.t].y)) for s in states
           if s.t in ref_at]
    if err:
        axes[2, 1].semilogy(*zip(*err), "m-", label="horizontal error [m]")
    axes[2, 1].legend(fontsize=8)
    for ax in axes.flat:
        _phases(ax, statuses)
        ax.grid(True, alpha=0.3)
    for ax in axes[2]:
        ax.set_xlabel("t [s]")
    axes[0, 0].set_title("Fig. 8: Cartesian tracking")
    paths.append(_save(fig, out / "fig8_cartesian.png"))

    # Fig. 11: the image trajectory over time
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for ax, key, label in ((axes[0], "u", "u [px]"), (axes[1], "v", "v [px]")):
        ax.plot(t_path, u_path if key == "u" else v_path, "k-", lw=2, label="desired")
        if in_path:
            ax.plot([m.t for m in in_path], [getattr(m, f"est_{key}") for m in in_path], "r--",
                    label="performed (Kalman)")
        ax.set_ylabel(label)
        ax.legend(fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[1].set_xlabel("t [s]")
    axes[0].set_title("Fig. 11: image trajectory")
    paths.append(_save(fig, out / "fig11_image_trajectory.png"))

    paths.append(_camera_strip(cfg, msgs, in_path, (u_path, v_path), out))
    return paths


def _camera_strip(cfg, msgs, in_path, desired, out: Path) -> Path:
    """Fig. 10: frames with the zone of interest, the detection, the estimate, the path."""
    frames = {f.time_s(): f for f in msgs.get(SIM_CAMERA.key, [])}
    tracks = sorted(msgs.get(VISION_TRACK.key, []), key=lambda m: m.t)
    chosen = [m for m in in_path if m.t in frames]
    chosen = [chosen[i] for i in np.linspace(0, len(chosen) - 1, min(STRIP_FRAMES, len(chosen)),
                                             dtype=int)] if chosen else []
    fig, axes = plt.subplots(1, max(1, len(chosen)), figsize=(3.2 * max(1, len(chosen)), 3))
    axes = np.atleast_1d(axes)
    for ax, target in zip(axes, chosen):
        frame = frames[target.t]
        ax.imshow(np.frombuffer(frame.data, np.uint8).reshape(frame.height, frame.width),
                  cmap="gray", vmin=0, vmax=255)
        ax.plot(*desired, "y-", lw=1)
        roi = zone_of_interest(cfg, tracks, target.t)
        if roi is not None:
            ax.add_patch(plt.Rectangle((roi.u - roi.half_u, roi.v - roi.half_v),
                                       2 * roi.half_u, 2 * roi.half_v, fill=False,
                                       color="red", lw=1))
        if target.detected:
            side = math.sqrt(target.area)
            ax.add_patch(plt.Rectangle((target.u - side / 2, target.v - side / 2), side, side,
                                       fill=False, color="lime", lw=1))
        ax.add_patch(plt.Rectangle((target.est_u - 3, target.est_v - 3), 6, 6, fill=False,
                                   color="yellow", lw=1.5))
        ax.set_title(f"t = {target.t:.2f} s", fontsize=9)
        ax.set_axis_off()
    return _save(fig, out / "fig10_camera.png")


def write_report(log_path: str | Path, out: str | Path, figures: list[Path],
                 metrics: dict | None = None) -> Path:
    """``index.html`` beside the figures: them, the metrics and the mission's phases; one
    static page with relative links, readable offline."""
    out = Path(out)
    log = read_log(log_path)
    meta = recorded_config(log)
    msgs = load_messages(log, meta[1] if meta else "flatnav")
    phases = "".join(f"<tr><td>{s.t:.2f}</td><td>{html.escape(s.phase)}</td>"
                     f"<td>{html.escape(s.detail)}</td></tr>"
                     for s in msgs.get(MISSION_STATUS.key, []))
    rows = "".join(f"<tr><td>{html.escape(str(k))}</td><td>{html.escape(_fmt(v))}</td></tr>"
                   for k, v in (metrics or {}).items())
    images = "".join(f'<figure><img src="{p.name}" alt="{p.stem}"><figcaption>{p.stem}'
                     f"</figcaption></figure>" for p in figures)
    page = (f"<!doctype html><html><head><meta charset=\"utf-8\"><title>flatnav flight "
            f"{html.escape(Path(log_path).name)}</title><style>body{{font-family:sans-serif;"
            f"margin:2em}}img{{max-width:100%}}table{{border-collapse:collapse}}td{{border:1px "
            f"solid #ccc;padding:2px 8px}}</style></head><body>"
            f"<h1>Flight {html.escape(str(log_path))}</h1><h2>Phases</h2><table>"
            f"<tr><td>t [s]</td><td>phase</td><td>detail</td></tr>{phases}</table>"
            f"<h2>Metrics</h2><table>{rows}</table><h2>Figures</h2>{images}"
            f"<script>{_IMAGE_CHECK}</script></body></html>\n")
    path = out / "index.html"
    path.write_text(page, encoding="utf-8")
    return path


# After loading, the page counts its figures that loaded and warns about any that did not
# (a report copied without its PNGs); the counts are attributes of <body> for the tests.
_IMAGE_CHECK = ("window.addEventListener('load',function(){var i=Array.from(document.images),"
                "b=i.filter(function(x){return !x.complete||x.naturalWidth===0;});"
                "document.body.dataset.imagesLoaded=i.length-b.length;"
                "document.body.dataset.imagesBroken=b.length;if(b.length){var p="
                "document.createElement('p');p.style.color='red';p.textContent=b.length+"
                "' figure(s) did not load';document.body.prepend(p);}});")


def _fmt(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)
