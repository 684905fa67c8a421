"""The simulated vehicle and camera (flatnav/sim/simulation.py): stepping and frame slots."""
import math

from flatnav.config import Config, config_from_dict
from flatnav.mission import start_state
from flatnav.sim.simulation import Simulation

CFG = Config()
HOVER = (CFG.vehicle.m * CFG.vehicle.g / 4,) * 4


def test_it_starts_on_the_ground_with_frame_zero_due():
    sim = Simulation(CFG)
    assert sim.state == start_state(CFG) and sim.state.z == 0.0
    assert [s.index for s in sim.frames_due()] == [0]
    assert sim.frames_due() == []


def test_one_control_period_per_advance_and_frames_at_their_slots():
    sim = Simulation(CFG)
    sim.frames_due()
    period = 1.0 / CFG.control.rate_hz
    slots = []
    for k in range(1, 101):      # one second
        slots += sim.advance(HOVER)
        assert sim.state.t == round(k * period / CFG.sim.dt_s) * CFG.sim.dt_s
    assert [s.index for s in slots] == list(range(1, 16))   # 15 Hz
    for s in slots:   # each frame is taken at the first physics step at or after its slot
        slot_t = s.index / CFG.camera.rate_hz
        assert slot_t - 1e-9 <= s.state.t < slot_t + CFG.sim.dt_s


def test_a_frame_makes_truth_altimeter_and_image_at_the_frame_time():
    sim = Simulation(CFG)
    frame = sim.frame(sim.frames_due()[0])
    assert frame.truth.t == frame.altimeter.t == frame.image.time_s() == 0.0
    assert (frame.image.width, frame.image.height, frame.image.encoding) == (320, 240, "mono8")
    assert len(frame.image.data) == 320 * 240


def test_divergence_stops_the_step_and_keeps_the_last_finite_state():
    sim = Simulation(CFG)
    sim.advance((math.nan,) * 4)
    assert sim.diverged and sim.diverged_at is not None and sim.diverged_at <= 0.01
    assert all(math.isfinite(v) for v in sim.state.values())


def _arrivals(cfg: Config, seconds: float = 2.0) -> list[tuple[float, int, float]]:
    """(arrival time, frame index, time taken) of every frame over ``seconds`` of hover."""
    sim = Simulation(cfg)
    out = [(sim.state.t, s.index, s.state.t) for s in sim.frames_due()]
    for _ in range(round(seconds * cfg.control.rate_hz)):
        slots = sim.advance(HOVER)
        out += [(sim.state.t, s.index, s.state.t) for s in slots]
    return out


def _late(latency_s: float, jitter_s: float, seed: int = 1) -> Config:
    return config_from_dict({"sim": {"seed": seed}, "faults": {"video_latencies": [
        {"start_s": 0.5, "duration_s": 0.5, "latency_s": latency_s, "jitter_s": jitter_s}]}})


def test_a_video_latency_holds_the_frames_of_its_window_in_order():
    plain, late = _arrivals(Config()), _arrivals(_late(0.2, 0.1))
    assert [(i, t) for _, i, t in late] == [(i, t) for _, i, t in plain]   # every frame, as taken
    period = 1.0 / CFG.control.rate_hz
    for (a0, _, t), (a, i, _) in zip(plain, late):
        if 0.5 <= t < 1.0:   # late by 0.2-0.3 s, to the control step at or after its arrival
            assert t + 0.2 - 1e-9 <= a <= t + 0.3 + period + 1e-9, (i, t, a)
        else:                # before the window on time; after it, never before the one before
            assert a == a0 or t >= 1.0, (i, t, a)
    arrivals = [a for a, _, _ in late]
    assert arrivals == sorted(arrivals)
    assert any(a > a0 for (a0, _, t), (a, _, _) in zip(plain, late) if t >= 1.0)  # queued behind
    jittered = [a - t for a, _, t in late if 0.5 <= t < 1.0]
    assert max(jittered) - min(jittered) > 0.03          # the jitter is there ...
    assert _arrivals(_late(0.2, 0.1)) == late            # ... seeded: the same again
    assert _arrivals(_late(0.2, 0.1, seed=2)) != late    # ... and another seed's another
