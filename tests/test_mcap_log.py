"""A recording cut anywhere reads back what was whole before the cut, and says it was cut
(a recorder killed, or its file stopped by a full disk, mid-record)."""

from services.mcap_log import McapLog, read_log
from flatnav.messages import SIM_STATE, encode
from flatnav.state import VehicleState


def test_a_recording_cut_at_any_byte_reads_back_its_whole_records(tmp_path):
    full = tmp_path / "full.mcap"
    log = McapLog(full, chunk_size=1024, config={"scenario": "paper"})   # several chunks
    for k in range(20):
        s = VehicleState.from_vector(k * 0.01, [0.1 * k] * 12)
        log.write(SIM_STATE.full_key(), encode(s), s.t)
    log.close()
    whole = read_log(full)
    assert whole.truncated is None and len(whole.records) == 20
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    for n in range(len(data) - 1):
        cut.write_bytes(data[:n])
        got = read_log(cut)
        assert got.truncated, n
        assert got.records == whole.records[:len(got.records)], n
