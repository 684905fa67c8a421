"""Video-link faults (flatnav/sim/link_faults.py)."""

import numpy as np
import pytest

from flatnav.config import SimConfig
from flatnav.sim.link_faults import LinkFaults

RATE = 15.0


def decisions(cfg, n, seed=None):
    faults = LinkFaults(cfg, RATE, seed)
    return np.array([faults.decide(k) for k in range(n)])


def test_rates_match_configuration():
    n = 20000
    d = decisions(SimConfig(drop_rate=0.1, corrupt_rate=0.2, drop_burst_frames=0), n)
    dropped, corrupted = d[:, 0], d[:, 1]
    assert not np.any(dropped & corrupted)
    assert dropped.mean() == pytest.approx(0.1, abs=0.01)
    # corruption applies to the delivered frames
    assert corrupted[~dropped].mean() == pytest.approx(0.2, abs=0.015)


def test_no_faults_by_default():
    d = decisions(SimConfig(), 2000)
    assert not d.any()


def test_deterministic_and_order_independent():
    cfg = SimConfig(drop_rate=0.3, corrupt_rate=0.3)
    a = decisions(cfg, 500, seed=5)
    b = decisions(cfg, 500, seed=5)
    np.testing.assert_array_equal(a, b)
    faults = LinkFaults(cfg, RATE, 5)
    assert [faults.decide(k) for k in range(499, -1, -1)][::-1] == [tuple(r) for r in a]
    assert not np.array_equal(a, decisions(cfg, 500, seed=6))


def test_burst_runs_have_configured_length_and_period():
    cfg = SimConfig(drop_burst_frames=6, drop_burst_every_s=2.0)
    dropped = decisions(cfg, 600)[:, 0]
    starts = [k for k in range(1, 600) if dropped[k] and not dropped[k - 1]]
    ends = [k for k in range(1, 600) if not dropped[k] and dropped[k - 1]]
    assert starts == list(range(30, 600, 30))
    assert all(e - s == 6 for s, e in zip(starts, ends))
    assert not dropped[:30].any()


def test_corrupted_frame_is_valid_and_different():
    rng = np.random.default_rng(1)
    frame = np.random.default_rng(0).integers(100, 210, (240, 320)).astype(np.uint8)
    before = frame.copy()
    changed = 0
    for _ in range(50):
        out = LinkFaults.corrupt(frame, rng)
        assert out.shape == (240, 320) and out.dtype == np.uint8
        changed += np.mean(out != frame) > 0.02
    np.testing.assert_array_equal(frame, before)   # input untouched
    assert changed == 50
