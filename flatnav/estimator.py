"""The state estimator: an extended Kalman filter (filterpy) on eq. 1, for flying without the
simulator's truth (``state/estimate``).

State (24): the 12 values of eq. 1 in ``VehicleState`` order, the gyro bias (3, body), the
accelerometer bias (3, body), the external force per unit mass f = F/m (3, world: wind,
unmodelled thrust), which enters the translational part of eq. 1 as in flatnav/dynamics.py,
and its rate f' (3): f is integrated from f', f' is a random walk (``force_rate_walk_std``;
0: f itself is the random walk of ``force_walk_std``). Control compensates f and f'
(flatnav/control.py, wind compensation).

Prediction: eq. 1 itself (``dynamics.step`` without the ground contact, RK4, sub-steps of at
most ``MAX_STEP_S``) driven by the thrusts the vehicle applies: the *commanded* ones
(``control/command``, zero-order hold from each command's time plus ``command_delay_s``, and
on the wall clock not before its arrival plus ``command_arrival_delay_s``; in hardware in
the loop the card's) under the vehicle's link rule (flatnav/vehicle_link.py): a
command computed for a time in a scheduled ``faults.command_gaps`` window never reached the
vehicle and is not applied (on a real link the sender learns this from the link, and in
hardware in the loop no card output comes back), and once the latest command applied is
older than ``sim.link_loss_s`` the prediction flies the vehicle's failsafe
(flatnav.control.failsafe_command on the estimate), as the vehicle does. With analytic Jacobians
(flatnav/estimator_jacobians.py; the image's by finite differences) (on the ground with a
thrust short of the weight the state is held instead);
white process noise on the accelerations, random walks on the biases and the force.

Corrections (each optional, whatever arrives):

- IMU (flatnav/sensors.py): accelerometer = specific force u1 e3 + R^T f + bias; gyro =
  body rates of the Euler rates + bias, only with ``fuse_gyro`` (off by default: the rates
  come from eq. 1 under the commands, docs/errata.md #7);
- altimeter: z;
- the target's image position (u, v) by eq. 5 (flatnav/camera.py) from the vehicle's
  position, attitude and yaw, the target being the mission's landmark at ``target.xy`` (the
  world frame is the target's; the paper never estimates a state: docs/errata.md #7); the
  blob's area, L W f^2 / Z_c^2, as a weak altitude cue.

A measurement beyond ``gate_sigma`` (Mahalanobis) is refused and counted, and so is a target
seen more than ``vision_max_jump_m`` on the ground from where the estimate puts the landmark,
however uncertain the filter; after
``GATED_RUN_INVALID`` refused in a row of one kind the estimate is not ``valid`` (the filter
has lost them). The filter's accelerometer and altimeter noise are its own settings, above
the sensors' (docs/errata.md #7: vibration, and the barometer kept out of the stiff
altitude loop).

Late measurements: frames reach the estimator after the control ticks that followed them
(vision's processing, the video link). The filter keeps a snapshot (x, P, the command
applied, the events at its own time already in x) at every tick for ``history_s`` and the
events it applied since; a measurement older than the filter's time rewinds to the last
snapshot before it and re-applies everything after it, in time order, so the estimate is
the same whatever the delay within the history. That includes the command computed for the
snapshot's own time: in lockstep it arrives at the next tick, after the snapshot was taken.
Older than the history: refused and counted (``late``); an event within ``TIME_EPS_S`` after
the tick (a sum of times, one rounding past it) is the tick's.

Checkpoint (``checkpoint``/``restored``): x, P and the latest command applied, at the
filter's time. A filter restored from one goes on from there with an empty history, and
its first tick predicts over what the dead one had and it did not (the commands and
samples since), under the same link rule.

``valid``: the filter is finite and its position and tilt deviations are below the
``valid_*`` limits; a target lost for seconds grows them (and ``valid`` falls); non-finite
inputs are refused by the decoder before they get here. Pure: no clock, no I/O.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from flatnav.camera import project
from flatnav.config import Config
from flatnav.control import failsafe_command, wrap_angle
from flatnav.dynamics import step
from flatnav.estimator_jacobians import imu_jacobian, transition
from flatnav.messages import EstimatorState, ImuSample, StateEstimate, VisionTarget
from flatnav.sensors import body_rates, specific_force
from flatnav.state import VehicleState
from flatnav.vehicle_link import in_command_gap, link_lost

N = 24
BG, BA, F, FR = slice(12, 15), slice(15, 18), slice(18, 21), slice(21, 24)
MAX_STEP_S = 0.005             # prediction sub-step (RK4)
_EPS = 1e-6                    # finite-difference step of the Jacobians
_YAW = 8
_VISION_COLS = [0, 1, 2, 6, 7, 8]   # position and attitude (eq. 5)
# The take-off state is at rest on the ground: its speeds and rates are known to be zero,
# so the first gyro and accelerometer samples are their biases, not a motion.
_REST_SPEED_STD, _REST_RATE_STD = 1e-3, 1e-4
REST_Z_M = 0.05   # below this with a thrust short of the weight: on the ground, at rest
TIME_EPS_S = 1e-9        # times closer than this are the same time (sums of periods)
GATED_RUN_INVALID = 10   # this many measurements of one kind refused in a row: not valid


@dataclass(order=True)
class Event:
    t: float
    seq: int
    kind: str = field(compare=False)      # command | imu | altimeter | vision
    data: Any = field(compare=False)


@dataclass(frozen=True)
class Command:
    thrust: tuple
    computed_for_t: float   # the state's time it was computed for: the link rule's clock


@dataclass
class _Snapshot:
    t: float
    x: np.ndarray
    P: np.ndarray
    thrust: tuple
    cmd_t: float | None
    at_t: frozenset   # seqs of the events at time t already in x (a command for t comes later)


class _Ekf(ExtendedKalmanFilter):
    """filterpy's EKF with the nonlinear prediction of eq. 1 (``u`` = (model, dt))."""

    def predict_x(self, u=0):
        model, dt = u
        self.x = model(self.x, dt)


def _jacobian(fn: Callable[[np.ndarray], np.ndarray], x: np.ndarray, cols) -> tuple:
    y0 = fn(x)
    J = np.zeros((len(y0), len(x)))
    for j in cols:
        xp = x.copy()
        xp[j] += _EPS
        J[:, j] = (fn(xp) - y0) / _EPS
    return y0, J


class Estimator:
    def __init__(self, cfg: Config, start: VehicleState):
        self.cfg, self.ec = cfg, cfg.estimator
        self.v = cfg.vehicle
        self.kf = _Ekf(N, 3)
        x = np.zeros(N)
        x[:12] = start.values()
        self.kf.x = x
        sc, ec = cfg.sensors, self.ec
        self.kf.P = np.diag(np.square(np.concatenate([
            [ec.init_position_std] * 3, [_REST_SPEED_STD] * 3, [ec.init_angle_std] * 3,
            [_REST_RATE_STD] * 3,
            [max(sc.gyro_bias_std, 1e-4)] * 3, [max(sc.accel_bias_std, 1e-3)] * 3,
            [ec.init_force_std] * 3, [ec.init_force_rate_std] * 3])))
        self.t = start.t
        self.thrust = (0.0, 0.0, 0.0, 0.0)   # the latest command applied
        self.cmd_t: float | None = None      # ... and the time it was computed for
        self._at_t: tuple[float, set] = (start.t, set())   # the events applied at self.t
        self.snapshots: deque[_Snapshot] = deque([self._snapshot()])
        self.applied: list[Event] = []     # events after the oldest snapshot, in time order
        self._seq = 0
        self.counts = {"late": 0, "gated": 0, "not_finite": 0, "applied": 0}
        self._gated_run: dict[str, int] = {}   # kind -> measurements refused in a row
        self._kind, self._fresh = "", True
        self._target_w = np.array([cfg.target.xy[0], cfg.target.xy[1], 0.0])
        self._area_m2 = cfg.target.length_m * cfg.target.width_m

    # -- checkpoint -----------------------------------------------------------------------

    def checkpoint(self) -> EstimatorState:
        return EstimatorState(t=self.t, x=self.kf.x.tolist(), p=self.kf.P.tolist(),
                              thrust=list(self.thrust), cmd_t=self.cmd_t)

    @classmethod
    def restored(cls, cfg: Config, st: EstimatorState) -> "Estimator":
        """The filter of checkpoint ``st`` (ValueError: not one of this filter's)."""
        x, P = np.asarray(st.x, dtype=float), np.asarray(st.p, dtype=float)
        if x.shape != (N,) or P.shape != (N, N) or len(st.thrust) != 4:
            raise ValueError(f"not an estimator checkpoint: x {x.shape}, P {P.shape}, "
                             f"{len(st.thrust)} thrusts (expected {N}, {N} x {N}, 4)")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            raise ValueError("not an estimator checkpoint: x or P not finite")
        est = cls(cfg, VehicleState.from_vector(st.t, x[:12]))
        est.kf.x, est.kf.P = x, P
        est.thrust, est.cmd_t = tuple(st.thrust), st.cmd_t
        est.snapshots = deque([est._snapshot()])
        return est

    # -- the timeline ---------------------------------------------------------------------

    def _snapshot(self) -> _Snapshot:
        at_t = self._at_t[1] if self._at_t[0] == self.t else ()
        return _Snapshot(self.t, self.kf.x.copy(), self.kf.P.copy(), self.thrust, self.cmd_t,
                         frozenset(at_t))

    def event(self, kind: str, t: float, data: Any) -> Event:
        self._seq += 1
        return Event(t, self._seq, kind, data)

    def command(self, computed_for_t: float, thrust, arrived_t: float | None = None) -> Event:
        """The event of a command computed for the state at ``computed_for_t``: it acts from
        ``command_delay_s`` later; ``arrived_t`` (the wall clock: when it reached the
        estimator), at the earliest ``command_arrival_delay_s`` after that (a command that
        control was slow to send reaches the vehicle that much later)."""
        acts = computed_for_t + self.ec.command_delay_s
        if arrived_t is not None:
            acts = max(acts, arrived_t + self.ec.command_arrival_delay_s)
        return self.event("command", acts, Command(tuple(thrust), computed_for_t))

    def tick(self, t: float, events: list[Event]) -> StateEstimate:
        """Apply ``events`` (any times, the late ones re-applied from the history), move the
        filter to ``t`` and return the estimate there."""
        oldest = self.snapshots[0].t
        fresh = []
        for e in events:
            if t < e.t <= t + TIME_EPS_S:
                e = replace(e, t=t)   # a sum of times, one rounding past the tick: at the tick
            if e.t < oldest or e.t > t:
                self.counts["late"] += 1   # before the history (or from the future): refused
            else:
                fresh.append(e)
        fresh.sort()
        redo_ticks: list[float] = []
        replay: list[Event] = []
        if fresh and fresh[0].t < self.t:
            # rewind to the last snapshot before the earliest event
            while len(self.snapshots) > 1 and self.snapshots[-1].t >= fresh[0].t:
                redo_ticks.append(self.snapshots.pop().t)
            snap = self.snapshots[-1]
            self.t, self.thrust, self.cmd_t = snap.t, snap.thrust, snap.cmd_t
            self.kf.x, self.kf.P = snap.x.copy(), snap.P.copy()
            self._at_t = (snap.t, set(snap.at_t))
            # everything after the snapshot, and what came at its time after it was taken
            replay = [e for e in self.applied
                      if e.t > snap.t or (e.t == snap.t and e.seq not in snap.at_t)]
        for e in fresh:
            bisect.insort(self.applied, e)
        # re-apply in time order; the rewound ticks get their snapshots again
        seq = sorted([(e.t, 0, e.seq, e) for e in replay + fresh] +
                     [(tt, 1, 0, None) for tt in redo_ticks], key=lambda r: r[:3])
        replayed = {e.seq for e in replay}
        for tt, _, _, e in seq:
            self._predict_to(tt)
            if e is None:
                self.snapshots.append(self._snapshot())
            else:
                self._fresh = e.seq not in replayed   # counted once, not at each re-apply
                self._apply(e)
        self._predict_to(t)
        if self.snapshots[-1].t < t:
            self.snapshots.append(self._snapshot())
        horizon = t - self.ec.history_s
        while len(self.snapshots) > 1 and self.snapshots[1].t <= horizon:
            self.snapshots.popleft()
        cut = bisect.bisect_left([e.t for e in self.applied], self.snapshots[0].t)
        del self.applied[:cut]
        return self.estimate()

    # -- prediction -----------------------------------------------------------------------

    def _model(self, thrust) -> Callable[[np.ndarray, float], np.ndarray]:
        m = self.v.m

        def f(x: np.ndarray, dt: float) -> np.ndarray:
            out = x.copy()
            f = x[F] + 0.5 * dt * x[FR]   # the force at the step's midpoint
            out[:12] = step(self.v, x[:12], thrust, dt, (f[0] * m, f[1] * m, f[2] * m),
                            ground=False)
            out[F] = x[F] + dt * x[FR]
            return out
        return f

    def _applied_thrust(self) -> tuple:
        """The thrusts the vehicle applies now, by its link rule (the module docstring)."""
        if self.cmd_t is None or not link_lost(self.cfg, self.t, self.cmd_t):
            return self.thrust
        state = VehicleState.from_vector(self.t, self.kf.x[:12])
        return failsafe_command(self.cfg.control, self.v, state).thrust

    def _resting(self, thrust: tuple) -> bool:
        """On the ground with a thrust that cannot lift it: the state is pinned (the ground
        contact is left out of the model: its Jacobian is not defined)."""
        x = self.kf.x
        return x[2] <= REST_Z_M and sum(thrust) / self.v.m + x[20] <= self.v.g

    def _predict_to(self, t: float) -> None:
        # held from here to t, as the vehicle holds a period's thrusts
        thrust = self._applied_thrust()
        if self._resting(thrust):
            self.t = max(self.t, t)
            return
        while t - self.t > 1e-12:
            dt = min(MAX_STEP_S, t - self.t)
            model = self._model(thrust)
            ec = self.ec
            q = np.zeros(N)
            q[3:6] = ec.accel_process_std ** 2 * dt
            q[9:12] = ec.angular_process_std ** 2 * dt
            q[12:18] = ec.bias_walk_std ** 2 * dt
            q[F] = ec.force_walk_std ** 2 * dt
            q[FR] = ec.force_rate_walk_std ** 2 * dt
            self.kf.F = transition(self.v, self.kf.x, thrust, dt)
            self.kf.Q = np.diag(q)
            self.kf.predict(u=(model, dt))
            self.t += dt
        if t > self.t - 1e-9:
            self.t = t   # exact tick times, not sums of sub-steps: events at a tick's time
                         # are then at the filter's time, not before it

    # -- corrections ----------------------------------------------------------------------

    def _apply(self, e: Event) -> None:
        if self._at_t[0] != self.t:
            self._at_t = (self.t, set())
        self._at_t[1].add(e.seq)
        if e.kind == "command":
            c: Command = e.data
            if not in_command_gap(self.cfg, c.computed_for_t) and (
                    self.cmd_t is None or c.computed_for_t >= self.cmd_t):
                self.thrust, self.cmd_t = c.thrust, c.computed_for_t
            return
        self._kind = e.kind
        if e.kind == "imu":
            self._imu(e.data)
        elif e.kind == "altimeter":
            std = self.ec.altimeter_std or self.cfg.sensors.altimeter_noise_std
            H = np.zeros((1, N))
            H[0, 2] = 1.0
            self._update(np.array([e.data.z]), self.kf.x[2:3].copy(), H,
                         np.array([[std ** 2 + 1e-6]]))
        elif e.kind == "vision":
            self._vision(e.data)

    def _imu(self, m: ImuSample) -> None:
        sc = self.cfg.sensors
        u1 = sum(self._applied_thrust()) / self.v.m

        x = self.kf.x
        hx = np.concatenate([np.array(body_rates(x[6], x[7], x[9:12])) + x[BG],
                             specific_force(self.v, x[:12], u1, x[F]) + x[BA]])
        accel_std = self.ec.accel_std or sc.accel_noise_std
        r = np.diag([sc.gyro_noise_std ** 2 + 1e-8] * 3 + [accel_std ** 2 + 1e-6] * 3)
        z, H = np.array([*m.gyro, *m.accel]), imu_jacobian(self.v, x, u1)
        rows = slice(0, 6) if self.ec.fuse_gyro else slice(3, 6)   # the accelerometer's only
        self._update(z[rows], hx[rows], H[rows], r[rows, rows])

    def _vision(self, m: VisionTarget) -> None:
        if not m.detected or m.u is None or m.v is None:
            return
        cam, ec = self.cfg.camera, self.ec
        with_area = m.area is not None and m.area > 0

        def h(x):
            p = project(cam, self._target_w, x[:3], x[6], x[7], x[8])
            out = [p.u, p.v]
            if with_area:
                out.append(self._area_m2 * (cam.focal_px / max(p.depth, 0.1)) ** 2)
            return np.array(out)
        z = [m.u, m.v] + ([m.area] if with_area else [])
        r = [ec.pixel_std ** 2] * 2 + ([(ec.area_std_frac * m.area) ** 2] if with_area else [])
        # the columns h depends on (position and attitude); the others are zero
        hx, H = _jacobian(h, self.kf.x, _VISION_COLS)
        x = self.kf.x
        depth = project(cam, self._target_w, x[:3], x[6], x[7], x[8]).depth
        if math.hypot(m.u - hx[0], m.v - hx[1]) * depth / cam.focal_px > ec.vision_max_jump_m:
            # however uncertain the filter: a blob this far from the landmark's place is
            # another one (the drone's own shadow, fixed in the image, once locked the
            # estimate while the vehicle flew away)
            self._refuse()
            return
        self._update(np.array(z), hx, H, np.diag(r))

    def _update(self, z: np.ndarray, hx: np.ndarray, H: np.ndarray, r: np.ndarray) -> None:
        """Correct with measurement ``z`` = h(x) + noise of covariance ``r``, h(x) = ``hx``
        and dh/dx = ``H`` at the current state."""
        y = z - hx
        if not np.all(np.isfinite(y)) or not np.all(np.isfinite(H)):
            self._count("not_finite")
            return
        S = H @ self.kf.P @ H.T + r
        d2 = float(y @ np.linalg.solve(S, y))
        if d2 > self.ec.gate_sigma ** 2 * len(z):
            self._refuse()
            return
        self._gated_run[self._kind] = 0
        before = (self.kf.x.copy(), self.kf.P.copy())
        self.kf.update(z, lambda _x: H, lambda _x: hx, R=r)
        self.kf.x[_YAW] = wrap_angle(float(self.kf.x[_YAW]))
        if not (np.all(np.isfinite(self.kf.x)) and np.all(np.isfinite(self.kf.P))):
            self.kf.x, self.kf.P = before
            self._count("not_finite")
            return
        self._count("applied")

    def _refuse(self) -> None:
        """A measurement refused: counted, and one more of its kind in a row."""
        self._count("gated")
        self._gated_run[self._kind] = self._gated_run.get(self._kind, 0) + 1

    def _count(self, what: str) -> None:
        if self._fresh:
            self.counts[what] += 1

    # -- output ---------------------------------------------------------------------------

    def estimate(self) -> StateEstimate:
        x, P = self.kf.x, self.kf.P
        std = np.sqrt(np.clip(np.diag(P), 0.0, None))
        ec = self.ec
        reason = ""
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            reason = "filter not finite"
        elif math.hypot(std[0], std[1]) > ec.valid_xy_std_m:
            reason = f"horizontal std {math.hypot(std[0], std[1]):.2f} m > valid_xy_std_m"
        elif std[2] > ec.valid_z_std_m:
            reason = f"altitude std {std[2]:.2f} m > valid_z_std_m"
        elif max(std[6], std[7]) > ec.valid_tilt_std_rad:
            reason = f"tilt std {max(std[6], std[7]):.3f} rad > valid_tilt_std_rad"
        elif any(n >= GATED_RUN_INVALID for n in self._gated_run.values()):
            kinds = sorted(k for k, n in self._gated_run.items() if n >= GATED_RUN_INVALID)
            reason = f"{', '.join(kinds)} refused {GATED_RUN_INVALID}+ times in a row: the " \
                     "measurements disagree with the estimate"
        vals = [float(v) if math.isfinite(v) else 0.0 for v in x[:12]]
        return StateEstimate(self.t, *vals, std=[float(s) for s in std[:12]],
                             force=[float(v) for v in x[F]], force_std=[float(s) for s in std[F]],
                             force_rate=[float(v) for v in x[FR]],
                             valid=not reason, reason=reason)
