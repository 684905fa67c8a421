"""Replay tests from the committed fixtures (tests/fixtures/README.md)."""
import json

import pytest

from conftest import FIXTURES
from flatnav.messages import VISION_TARGET
from services.mcap_log import McapLog, read_log, recorded_config
from services.replay import DEFAULT_TOL, ReplayError, _differences, replay


def _replay_capturing(monkeypatch, *args, **kw):
    """replay(), and the (recorded, replayed) payloads it compared, per output key."""
    import services.replay as replay_module

    compared = {}
    compare = replay_module._compare

    def capture(key, recorded, replayed, tol):
        compared[key] = (list(recorded), list(replayed))
        return compare(key, recorded, replayed, tol)

    monkeypatch.setattr(replay_module, "_compare", capture)
    return replay(*args, **kw), compared


def _assert_matches_the_fixture(result, compared):
    """Every output matches with no mismatch, and every replayed payload decodes to the
    value recorded, within the replay's tolerance for floating point's last bits: the
    committed fixtures were written before msgspec formatted the floats (``1e-05`` is now
    ``0.00001``), so they are equal in value, not always in bytes, and on another machine
    (an AVX-512 EPYC replays control's thrust 1.6397601862581463 for the recorded
    ...461 from t = 7.27 s, the base commit as well)."""
    assert result.ok, result.summary()
    assert all(d.recorded > 0 and d.mismatched == 0 and d.replayed == d.recorded
               and d.identical + d.within_tol == d.recorded for d in result.topics), result.summary()
    assert set(compared) == {d.key for d in result.topics}
    for key, (recorded, replayed) in compared.items():
        assert len(recorded) == len(replayed) > 0, key
        for i, (a, b) in enumerate(zip(recorded, replayed)):
            assert _differences(json.loads(a), json.loads(b), DEFAULT_TOL) == [], \
                f"{key} message {i}"


@pytest.mark.parametrize("service", ["vision", "planner", "control", "estimator"])
def test_fixture_replays_exactly(service, monkeypatch):
    result, compared = _replay_capturing(monkeypatch, FIXTURES / f"{service}.mcap", service)
    assert result.inputs > 50
    _assert_matches_the_fixture(result, compared)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("service", ["vision", "planner", "control", "estimator"])
def test_fixture_replays_exactly_through_the_service_process(service, monkeypatch):
    """python -m services.node NAME on a private loopback router, fed over Zenoh."""
    result, compared = _replay_capturing(monkeypatch, FIXTURES / f"{service}.mcap", service,
                                         transport="zenoh")
    _assert_matches_the_fixture(result, compared)


def _altered(src, dst, key, index, change):
    log = read_log(src)
    config, prefix = recorded_config(log)
    out = McapLog(dst, prefix, config=config)
    n = -1
    for k, payload, t, _ in log.records:
        if k == key:
            n += 1
            if n == index:
                msg = json.loads(payload)
                change(msg)
                payload = json.dumps(msg, separators=(",", ":")).encode()
        out.write(k, payload, t)
    out.close()


@pytest.mark.timeout(120)
def test_an_altered_vision_output_is_a_mismatch(tmp_path):
    src = FIXTURES / "vision.mcap"
    log = read_log(src)
    key = VISION_TARGET.full_key(recorded_config(log)[1])
    targets = [json.loads(p) for k, p, _, _ in log.records if k == key]
    tracked = [i for i, m in enumerate(targets) if m["est_u"] is not None]
    i = tracked[len(tracked) // 2]
    _altered(src, tmp_path / "a.mcap", key, i, lambda m: m.update(est_u=m["est_u"] + 0.01))
    for transport in ("inproc", "zenoh"):
        result = replay(tmp_path / "a.mcap", "vision", transport=transport)
        assert not result.ok
        d = result.topics[0]
        assert d.mismatched == 1 and d.identical == d.recorded - 1
        assert d.first_mismatch.startswith(f"message {i}: .est_u")


def test_a_missing_output_is_a_mismatch(tmp_path):
    src = FIXTURES / "planner.mcap"
    log = read_log(src)
    config, prefix = recorded_config(log)
    out = McapLog(tmp_path / "p.mcap", prefix, config=config)
    for k, payload, t, _ in log.records:
        if not k.endswith("/planner/plan"):
            out.write(k, payload, t)
    out.close()
    result = replay(tmp_path / "p.mcap", "planner")
    plan = next(d for d in result.topics if d.key.endswith("planner/plan"))
    assert not result.ok and plan.recorded == 0 and plan.replayed == 1
    assert "only in the replay" in plan.first_mismatch


def test_differences_within_and_beyond_the_tolerance():
    a = {"t": 1.0, "u": [1.0, 2.0], "mode": "track", "ok": True}
    assert _differences(a, {**a, "u": [1.0, 2.0 + 1e-12]}, 1e-9) == []
    assert _differences(a, {**a, "u": [1.0, 2.0 + 1e-12]}, 0.0) == \
        [".u[1]: recorded 2.0, replayed 2.000000000001 (diff 1e-12)"]
    assert _differences(a, {**a, "mode": "hover"}, 1e-9) == [".mode: 'track' != 'hover'"]
    assert _differences(a, {**a, "ok": 1}, 1e-9) == [".ok: True != 1"]   # a bool is not a number
    assert _differences(a, {**a, "u": [1.0]}, 1e-9) == [".u: 2 items != 1"]
    assert _differences(a, {"t": 1.0}, 1e-9) == [   # fields missing, each named
        ".mode: present in only one", ".ok: present in only one", ".u: present in only one"]


def test_unknown_service_and_no_inputs(tmp_path):
    with pytest.raises(ReplayError, match="one of vision, planner, control"):
        replay(FIXTURES / "vision.mcap", "sim")
    log = read_log(FIXTURES / "control.mcap")
    config, prefix = recorded_config(log)
    only_outputs = McapLog(tmp_path / "o.mcap", prefix, config=config)
    for k, payload, t, _ in log.records:
        if k.endswith("/control/command"):
            only_outputs.write(k, payload, t)
    only_outputs.close()
    with pytest.raises(ReplayError, match="no inputs of control"):
        replay(tmp_path / "o.mcap", "control")


def test_a_replay_that_compares_nothing_fails(capsys):
    """Not "outputs match" when no output message was compared."""
    from flatnav_app.cli import main as flatnav_main
    from services.replay import ReplayResult, TopicDiff

    # the estimator's outputs are not topics of the flatnav that made this recording
    result = replay(FIXTURES / "control.mcap", "estimator")
    assert result.inputs > 0 and result.topics == [] and not result.ok
    assert flatnav_main(["replay", str(FIXTURES / "control.mcap"), "--service", "estimator"]) == 1
    text = capsys.readouterr().out
    assert "nothing compared" in text and "outputs match" not in text
    # topics known, but none recorded and none replayed
    assert not ReplayResult("planner", 10, [TopicDiff("p/planner/plan", 0, 0)]).ok
    assert ReplayResult("planner", 10, [TopicDiff("p/planner/plan", 0, 0),
                                        TopicDiff("p/lockstep/ack", 1, 1, identical=1)]).ok
