"""The simulated vehicle and camera (flatnav/sim/simulation.py): stepping and frame slots."""
import math

from flatnav.config import Config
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
