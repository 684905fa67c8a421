"""Hardware in the loop: control -> radio -> a real pseudo-terminal pair -> the card
emulator -> card/output -> the sim, every topic recorded (flatnav run --endpoint hil)."""
import pytest

from conftest import FIXTURES, processes_with, unique_prefix, wait_until
from flatnav.messages import CARD_OUTPUT, CONTROL_COMMAND, RADIO_STATUS
from flatnav.radio_link import code_to_thrust, codes_for, dac_words, neutral_codes
from services.mcap_log import load_messages
from services.scenarios import load_scenario
from services.signing import KEY_VARIABLE

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]


@pytest.fixture(scope="module")
def hil_flight(tmp_path_factory):
    from services.launcher import run_zenoh
    from services.processes import clean_env
    import os

    out = tmp_path_factory.mktemp("hil")
    prefix = unique_prefix()
    # signed frames: the key in the environment of the radio and the card, never in the
    # scenario; the counter reserve in the test's folder, not the user's
    env = {**clean_env(os.environ), "FLATNAV_PREFIX": prefix, KEY_VARIABLE: "5a" * 16}
    scenario = out / "signed.toml"
    scenario.write_text(f'base = "{FIXTURES / "short.toml"}"\n\n[radio]\n'
                        f'counter_file = "{out / "radio-counter"}"\n')
    scenario = str(scenario)
    _, cfg = load_scenario(scenario)
    metrics = run_zenoh(cfg, scenario, out, progress=False, env=env, endpoint="hil")
    assert wait_until(lambda: processes_with(prefix) == [], 10.0)
    return cfg, out, prefix, metrics


def test_the_mission_flies_through_the_serial_link(hil_flight):
    _, out, _, m = hil_flight
    assert m["phase"] == "done" and m["mode"] == "realtime" and m["restarts"] == {}
    assert m["radio_frames_sent"] > 1000 and m["radio_errors"] == 0
    assert m["radio_rejected_commands"] == 0 and m["radio_reconnects"] == 0
    assert m["rms_xy_m"] < 0.01   # 16-bit codes and the serial latency, against ~1 mm
    assert "0 steps levelling on a lost link" in (out / "sim.log").read_text()
    # every frame signed, and the card took them: no MAC or replay refusals
    assert "signed frames from counter" in (out / "radio.log").read_text()
    assert int((out / "radio-counter").read_text()) > 0
    card_log = (out / "card.log").read_text()
    assert "'rejected': {}" in card_log, card_log   # whole: a stuck card's stacks are in it


def test_every_dac_word_stands_for_a_commanded_thrust(hil_flight):
    cfg, out, prefix, _ = hil_flight
    msgs = load_messages(out / "flight.mcap", prefix)
    commanded = {codes_for(cfg.radio, c.thrust) for c in msgs[CONTROL_COMMAND.key]}
    outputs = msgs[CARD_OUTPUT.key]
    applied = [o for o in outputs if not o.failsafe]
    assert len(applied) > 1000
    for o in outputs:
        assert o.words == dac_words(o.codes)
        assert o.thrust == pytest.approx([code_to_thrust(cfg.radio, i, c)
                                          for i, c in enumerate(o.codes)])
        if o.failsafe:
            assert tuple(o.codes) == neutral_codes(cfg.radio)
        else:
            assert tuple(o.codes) in commanded
    # quantisation: the card drives every commanded thrust in its range to within half a
    # code step (one step, ~1.5e-4 N here, is vref / 65535 V of the channel's window)
    cal = cfg.radio
    for i in range(4):
        step_n = code_to_thrust(cal, i, 1) - code_to_thrust(cal, i, 0)
        assert 0.0 < step_n < 2e-4
        for c in msgs[CONTROL_COMMAND.key]:
            if cal.thrust_min_n <= c.thrust[i] <= cal.thrust_max_n:
                driven = code_to_thrust(cal, i, codes_for(cal, c.thrust)[i])
                assert abs(driven - c.thrust[i]) <= 0.5 * step_n + 1e-12, (c.t, i)


def test_radio_status_is_published_at_least_once_a_second(hil_flight):
    _, out, prefix, m = hil_flight
    status = load_messages(out / "flight.mcap", prefix)[RADIO_STATUS.key]
    times = [s.t for s in status if s.t > 0]
    assert len(status) >= m["sim_s"] and all(s.port.startswith("/dev/pts/") for s in status)
    assert max(b - a for a, b in zip(times, times[1:])) <= 1.0
