"""mavlink_dialect.tlog across processes: read by mavutil in a child, a writer killed by SIGKILL."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

from tlog_frames import sample_frames, write_log

from mavlink_dialect.tlog import read_tlog


def test_readable_by_mavutil(tmp_path: Path) -> None:
    frames = sample_frames()
    path = tmp_path / "m.tlog"
    stamps = write_log(path, frames)
    ours = [(r.msg.get_type(), r.t_us) for r in read_tlog(path)]
    # In a child process: the dialect switch of mavutil is process-global.
    script = (
        "import sys\n"
        "from mavlink_dialect import install_as_pymavlink_dialect, DIALECT_NAME\n"
        "install_as_pymavlink_dialect()\n"
        "from pymavlink import mavutil\n"
        "m = mavutil.mavlink_connection(sys.argv[1], dialect=DIALECT_NAME)\n"
        "while True:\n"
        "    msg = m.recv_msg()\n"
        "    if msg is None: break\n"
        "    print(msg.get_type(), round(msg._timestamp * 1e6))\n")
    out = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True,
                         text=True, timeout=60, check=True).stdout.split("\n")
    theirs = [(line.split()[0], int(line.split()[1])) for line in out if line]
    assert len(theirs) == len(frames)
    assert [k for k, _ in theirs] == [k for k, _ in ours]
    # float seconds in mavutil: within a microsecond
    assert all(abs(a - b) <= 1 for (_, a), (_, b) in zip(theirs, ours, strict=True))
    assert [t for _, t in ours] == stamps


def test_sigkill_loses_at_most_the_flush_interval(
    tmp_path: Path, child_process: Callable[..., subprocess.Popen[bytes]]
) -> None:
    """The records lost by SIGKILL were written within one flush interval (0.1 s).

    The child stamps each record with the writer's own clock (CLOCK_MONOTONIC) and prints
    the stamp once written.  A flush reads that clock after its record, so every record
    after the last flushed one is stamped no earlier than that flush and, being unflushed,
    checked the clock less than 0.1 s after it: the lost records span less than 0.1 s of
    the child's time, however the machine schedules it.
    """
    path = tmp_path / "k.tlog"
    script = (
        "import sys, time\n"
        "from mavlink_dialect.tlog import TlogWriter\n"
        "from mavlink_dialect import mavlink\n"
        "from mavlink_dialect.links import make_codec\n"
        "c = make_codec(1, 1)\n"
        "w = TlogWriter(sys.argv[1], flush_interval_s=0.1)\n"
        "k = 0\n"
        "while True:\n"
        "    f = mavlink.MAVLink_system_time_message(k, k).pack(c)\n"
        "    t_us = round(time.monotonic() * 1e6)\n"
        "    w.write(t_us, f)\n"
        "    print(t_us, flush=True)\n"
        "    k += 1\n"
        "    time.sleep(0.002)\n")
    proc = child_process([sys.executable, "-c", script, str(path)], stdout=subprocess.PIPE)
    assert proc.stdout is not None
    written: list[int] = []
    while len(written) < 300:  # 0.6 s at 500 records/s on an idle machine
        line = proc.stdout.readline()
        assert line, "the writer exited"
        written.append(int(line))
    proc.kill()
    proc.wait()
    written += [int(line) for line in proc.stdout.read().split()]
    records = list(read_tlog(path))
    assert records, "nothing flushed"
    # a prefix of what was written (plus perhaps one written but not yet printed)
    assert all(r.msg.time_boot_ms == k for k, r in enumerate(records))
    assert len(records) <= len(written) + 1
    assert [r.t_us for r in records[: len(written)]] == written[: len(records)]
    lost = written[len(records):]
    if lost:
        assert lost[-1] - lost[0] <= 100_000, (len(lost), lost[-1] - lost[0])  # us, +-1 rounding
