"""No data lost (issue 12): the .tlog reaches the file while its writer lives and loses nothing
on kill -9 beyond its flush period; run-folder files are whole or absent, never truncated; the
soak's file check tells a truncated file from a whole one. Real processes, real SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from waiting import wait_until

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from mavlink_fleet import contract, transport  # noqa: E402
from slungload import atomic_file  # noqa: E402
from slungload.soak import check_file, check_run_folder, read_tlog  # noqa: E402

WAIT_S = 120.0

# writes N packets (a counter in each), then stays quiet: nothing more to write, nothing that
# closes the file, until it is killed
TLOG_WRITER = textwrap.dedent("""
    import os, sys, time
    os.environ.setdefault("MAVLINK20", "1")
    from mavlink_fleet import contract, transport
    tlog = transport.TlogWriter(sys.argv[1])
    mav = contract.mavlink.MAVLink(None, srcSystem=100, srcComponent=1)
    n = int(sys.argv[2])
    for k in range(n):
        tlog.write(contract.named_float(mav, k * 0.01, "tens1", float(k)).pack(mav))
    print("written", flush=True)
    time.sleep(600)
""")


def _counters(path: Path) -> list[float]:
    log = mavutil.mavlink_connection(str(path))
    got = []
    while (m := log.recv_msg()) is not None:
        assert m.get_type() != "BAD_DATA"
        got.append(m.value)
    return got


def test_the_tlog_reaches_the_file_without_a_close_and_survives_kill_9(tmp_path: Path):
    path = tmp_path / "quiet.tlog"
    n = 500  # ~ 20 KiB: under the 64 KiB buffer, which alone would keep it all in memory
    proc = subprocess.Popen([sys.executable, "-c", TLOG_WRITER, str(path), str(n)],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "written"
    # the flusher writes it out within its period, though the writer neither writes nor closes
    wait_until(lambda: path.is_file() and len(_counters(path)) == n, WAIT_S,
               lambda: f"{len(_counters(path))} of {n} records in the file")
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert _counters(path) == [float(k) for k in range(n)]


def test_the_tlog_flushes_on_close(tmp_path: Path):
    path = tmp_path / "closed.tlog"
    tlog = transport.TlogWriter(str(path), flush_every_s=3600.0)  # only close can flush
    mav = contract.mavlink.MAVLink(None, srcSystem=100, srcComponent=1)
    for k in range(10):
        tlog.write(contract.named_float(mav, k * 0.01, "tens1", float(k)).pack(mav))
    assert path.stat().st_size == 0  # buffered
    tlog.close()
    assert _counters(path) == [float(k) for k in range(10)]
    with pytest.raises(ValueError, match="flush_every_s"):
        transport.TlogWriter(str(tmp_path / "x.tlog"), flush_every_s=0.0)


# rewrites one big file again and again, each time whole (atomic_file) or, with "plain", in
# place (write_text), until killed
REWRITER = textwrap.dedent("""
    import json, sys
    from pathlib import Path
    from slungload import atomic_file
    path, how = Path(sys.argv[1]), sys.argv[2]
    doc = json.dumps({"x": list(range(400_000))})  # ~3 MB: a write takes a while
    print("writing", flush=True)
    while True:
        if how == "atomic":
            atomic_file.write_text(path, doc)
        else:
            path.write_text(doc)
""")


@pytest.mark.parametrize("how", ["atomic", "plain"])
def test_a_file_killed_mid_write_is_whole_or_absent_only_when_written_atomically(
        how, tmp_path: Path):
    """Kill -9 a process that rewrites metrics.json in a loop, ten times at random moments:
    written through atomic_file, the file always parses (or is not there yet); written in
    place, some kill finds it truncated, which shows the check can fail."""
    rng = np.random.default_rng(12)
    broken = 0
    for k in range(10):
        run = tmp_path / f"{how}{k}"
        run.mkdir()
        path = run / "metrics.json"
        proc = subprocess.Popen([sys.executable, "-c", REWRITER, str(path), how],
                                stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "writing"
        time.sleep(rng.uniform(0.0, 0.3))  # a random moment of the loop, not a wait on speed
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        found = check_run_folder(run)
        leftovers = [n for n in found if atomic_file.is_temporary(run / n)]
        whole = {n: w for n, w in found.items() if n not in leftovers}
        if how == "atomic":
            assert all(w is None for w in whole.values()), whole  # whole, or absent
            assert len(leftovers) <= 1  # at most the temporary of the write it was in
        broken += sum(w is not None for w in whole.values())
    if how == "plain":
        assert broken > 0, "ten kills never found a truncated in-place write"


def test_the_file_check_tells_truncated_files_from_whole_ones(tmp_path: Path):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2, 2))
    fig.subplots().plot([0, 1], [1, 0])
    fig.savefig(tmp_path / "a.png")
    np.savez_compressed(tmp_path / "t.npz", x=np.arange(100_000.0))
    (tmp_path / "m.json").write_text(json.dumps({"a": 1}))
    (tmp_path / "e.jsonl").write_text('{"event": "x"}\n{"event": "y"}\n')
    (tmp_path / "mission.toml").write_text('name = "x"\n[flight]\naltitude_m = 10.0\n')
    assert check_run_folder(tmp_path) == {n: None for n in
                                          ("a.png", "e.jsonl", "m.json", "mission.toml", "t.npz")}
    for name in ("a.png", "t.npz", "m.json", "e.jsonl", "mission.toml"):
        data = (tmp_path / name).read_bytes()
        (tmp_path / name).write_bytes(data[: len(data) * 2 // 3])
        assert check_file(tmp_path / name) is not None, name
    (tmp_path / ".metrics.tmp-12.json").write_text("{}")
    assert "temporary" in check_file(tmp_path / ".metrics.tmp-12.json")
    (tmp_path / "core").write_text("")
    assert "unknown kind" in check_file(tmp_path / "core")


def test_read_tlog_counts_bad_data_and_finds_the_last_payload_time(tmp_path: Path):
    path = tmp_path / "f.tlog"
    tlog = transport.TlogWriter(str(path))
    mav = contract.mavlink.MAVLink(None, srcSystem=contract.SYS_PAYLOAD, srcComponent=1)
    for t in (1.0, 2.5, 3.25):
        tlog.write(contract.local_position(mav, t, np.zeros(3), np.zeros(3)).pack(mav))
    tlog.close()
    back = read_tlog(path, 4)
    assert (back.packets, back.bad_data, back.last_payload_time_s) == (3, 0, 3.25)
    bad = bytearray(contract.local_position(mav, 4.0, np.zeros(3), np.zeros(3)).pack(mav))
    bad[12] ^= 0xFF  # a payload byte: the checksum no longer matches
    with open(path, "ab") as f:  # a corrupt record, with its time stamp
        f.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(bad))
    assert read_tlog(path, 4).bad_data > 0
