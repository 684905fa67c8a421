"""The radio link's signing key and frame counter (services/signing.py,
flatnav/radio_link.py ``counter_start``): the key never from the scenario, a key file
others can read refused, a counter that survives the wall clock."""
import pytest

from flatnav.config import ConfigError, RadioConfig, config_from_dict
from flatnav.radio_link import (COUNTER_EPOCH_S, COUNTER_MAX, COUNTER_RESERVE, counter_start,
                                next_reserve)
from services.signing import KEY_VARIABLE, CounterReserve, SigningError, load_key

KEY = "000102030405060708090a0b0c0d0e0f"


def _key_file(tmp_path, text: str = KEY + "\n", mode: int = 0o600):
    path = tmp_path / "radio.key"
    path.write_text(text)
    path.chmod(mode)
    return RadioConfig(key_file=str(path))


def test_the_key_comes_from_the_environment_or_a_file_only_its_owner_reads(tmp_path):
    assert load_key(RadioConfig(), {}) is None                 # neither: unsigned frames
    assert load_key(_key_file(tmp_path), {}) == bytes.fromhex(KEY)
    other = "ff" * 16
    assert load_key(_key_file(tmp_path), {KEY_VARIABLE: other}) == bytes.fromhex(other)


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o620])
def test_a_key_file_others_can_read_or_write_is_refused(tmp_path, mode):
    with pytest.raises(SigningError, match=f"others can read it \\(mode 0{mode:o}\\): chmod 600"):
        load_key(_key_file(tmp_path, mode=mode), {})


@pytest.mark.parametrize("text, env, error", [
    ("abc\n", None, "radio.key_file .*: expected 32 hex digits"),
    (None, "xyz", f"{KEY_VARIABLE}: expected 32 hex digits"),
    (None, KEY + "00", f"{KEY_VARIABLE}: expected 32 hex digits"),
])
def test_a_key_that_is_not_16_bytes_of_hex_is_refused(tmp_path, text, env, error):
    cfg = _key_file(tmp_path, text) if text else RadioConfig()
    with pytest.raises(SigningError, match=error):
        load_key(cfg, {KEY_VARIABLE: env} if env else {})


def test_a_missing_key_file_is_refused_not_taken_for_unsigned(tmp_path):
    with pytest.raises(SigningError, match="radio.key_file .*nope"):
        load_key(RadioConfig(key_file=str(tmp_path / "nope")), {})


def test_a_scenario_with_the_key_in_it_is_refused():
    with pytest.raises(ConfigError, match="never in a scenario"):
        config_from_dict({"radio": {"key_hex": KEY}})


def test_the_counter_starts_from_the_clock_above_the_reserve_and_never_below_zero():
    now = 1.8e9
    assert counter_start(now, None) == round((now - COUNTER_EPOCH_S) * 1e5)
    assert counter_start(now, 10) == counter_start(now, None)        # the clock is above
    high = counter_start(now, None) + 12345
    assert counter_start(now - 3600.0, high) == high                 # a clock set back
    assert counter_start(1.0e9, None) == 0                           # before 2015: from 0
    assert counter_start(-1.0, 7) == 7
    with pytest.raises(ValueError, match="48-bit"):
        counter_start(now, COUNTER_MAX - COUNTER_RESERVE + 1)


def test_the_reserve_is_written_whole_and_read_back(tmp_path):
    path = tmp_path / "state" / "radio-counter"
    reserve = CounterReserve(path)
    assert reserve.reserved is None                                 # first use
    assert next_reserve(1000, reserve.reserved) == 1000 + COUNTER_RESERVE
    assert next_reserve(1000 + COUNTER_RESERVE - 1, 1000 + COUNTER_RESERVE) is None
    assert next_reserve(1000 + COUNTER_RESERVE, 1000 + COUNTER_RESERVE) \
        == 1000 + 2 * COUNTER_RESERVE
    reserve.write(next_reserve(1000, reserve.reserved))
    assert reserve.reserved == 1000 + COUNTER_RESERVE
    assert CounterReserve(path).reserved == 1000 + COUNTER_RESERVE
    assert not (tmp_path / "state" / "radio-counter.tmp").exists()
    path.write_text("garbage\n")
    with pytest.raises(SigningError, match="is not a counter"):
        CounterReserve(path)
