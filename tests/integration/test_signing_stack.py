"""MAVLink 2 signing on a real-time stack (defect 8): unsigned frames change nothing.

The autopilot runs with ``--signing-key FILE``.  Two plain pymavlink ground stations
(mavutil, our dialect) talk to it: one signing with the key (``setup_signing``, as any
pymavlink user would), one not.  The vehicle's state is read through the signed one
(HEARTBEAT, PARAM_VALUE, COMMAND_ACK) and its flight log.  Then ``gcs signing``
provisions, changes and removes the key of a second vehicle.
"""

from __future__ import annotations

import os
import stat
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from live_stack import LiveStack
from support import one_line_error, run_module

import mavlink_dialect
from mavlink_dialect import mavlink as M
from mavlink_dialect.signing import KeyFile, now_timestamp

pytestmark = pytest.mark.timeout(120)

KEY = bytes(range(100, 132))
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED
STABILIZED, OFFBOARD, HOLD = 7 << 16, 6 << 16, 4 << 16 | 3 << 24


class Station:
    """A pymavlink ground station in a thread: heartbeats, optional setpoints, what it got."""

    def __init__(self, url: str, key: bytes | None, system_id: int) -> None:
        mavlink_dialect.install_as_pymavlink_dialect()
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(url, dialect=mavlink_dialect.DIALECT_NAME,
                                               source_system=system_id, source_component=190)
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True, link_id=7)
        self.got: list[tuple[float, Any]] = []
        self.streaming = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_beat = next_setpoint = 0.0
        mav = self.conn.mav
        while not self._stop.is_set():
            now = time.monotonic()
            with self._lock:
                if now >= next_beat:
                    mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4)
                    next_beat = now + 1.0
                if self.streaming.is_set() and now >= next_setpoint:
                    mav.set_attitude_target_send(0, 1, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.5)
                    next_setpoint = now + 0.05
            msg = self.conn.recv_match(blocking=True, timeout=0.01)
            while msg is not None:
                if msg.get_srcSystem() == 1 and msg.get_srcComponent() == 1:
                    with self._lock:
                        self.got.append((time.monotonic(), msg))
                msg = self.conn.recv_match(blocking=False)

    def send(self, fn: Callable[[Any], None]) -> float:
        """Call ``fn(mav)`` to send; returns the time, for :meth:`wait`."""
        with self._lock:
            t = time.monotonic()
            fn(self.conn.mav)
        return t

    def wait(self, kind: str, since: float, pred: Callable[[Any], bool] = lambda m: True,
             timeout: float = 3.0) -> Any:
        """The first ``kind`` received after ``since`` that satisfies ``pred`` (or None)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                for t, m in self.got:
                    if t >= since and m.get_type() == kind and pred(m):
                        return m
            time.sleep(0.05)
        return None

    def command(self, command: int, *params: float, timeout: float = 1.5) -> int | None:
        """COMMAND_LONG (retried); the ACK's result, None without one."""
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        for attempt in range(3):
            t = self.send(lambda mav, a=attempt: mav.command_long_send(1, 1, command, a, *p))
            ack = self.wait("COMMAND_ACK", t, lambda m: m.command == command, timeout)
            if ack is not None:
                return int(ack.result)
        return None

    def param(self, name: str) -> float:
        """The vehicle's value of ``name`` (PARAM_REQUEST_READ)."""
        t = self.send(lambda mav: mav.param_request_read_send(1, 1, name.encode(), -1))
        msg = self.wait("PARAM_VALUE", t, lambda m: m.param_id == name)
        assert msg is not None, f"no PARAM_VALUE {name}"
        return float(msg.param_value)

    def state(self) -> tuple[bool, int]:
        """(armed, custom_mode) of the next HEARTBEAT."""
        msg = self.wait("HEARTBEAT", time.monotonic())
        assert msg is not None, "no HEARTBEAT"
        return bool(msg.base_mode & ARMED), int(msg.custom_mode)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.conn.close()


@pytest.fixture(scope="module")
def signed_stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[LiveStack, Path]]:
    work = tmp_path_factory.mktemp("signing")
    KeyFile.load(work / "vehicle.key").set_key(KEY)
    stack = LiveStack(work / "log", autopilot_args=["--signing-key", str(work / "vehicle.key")],
                      sim_args=["--altitude-m", "100"])
    try:
        yield stack, work
    finally:
        stack.close()


def test_unsigned_frames_change_nothing_and_signed_ones_work(
        signed_stack: tuple[LiveStack, Path]) -> None:
    stack, work = signed_stack
    signed = Station(f"udpout:127.0.0.1:{stack.gcs_local_port()}", KEY, 255)
    plain = Station(f"udpin:127.0.0.1:{stack.gcs_port}", None, 254)
    try:
        assert signed.state() == (False, STABILIZED)
        hb = plain.wait("HEARTBEAT", 0.0)
        assert hb is not None and hb.get_msgbuf()[2] & 0x01  # the vehicle signs
        assert signed.wait("HEARTBEAT", 0.0, lambda m: m.get_signed()) is not None
        kappa = signed.param("ATT_KAPPA")

        # Unsigned: ARM, PARAM_SET, DO_SET_MODE, SET_ATTITUDE_TARGET, BA_DISTURBANCE.
        assert plain.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, timeout=0.7) is None
        plain.send(lambda mav: mav.param_set_send(1, 1, b"ATT_KAPPA", 0.07,
                                                  M.MAV_PARAM_TYPE_REAL32))
        assert plain.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 3, timeout=0.7) is None
        plain.streaming.set()
        plain.send(lambda mav: mav.ba_disturbance_send(1, 0, 0, 0.3, [0.02, 0, 0], [0, 0, 0],
                                                       0))
        time.sleep(1.0)
        assert signed.state() == (False, STABILIZED)
        assert signed.param("ATT_KAPPA") == kappa
        # No setpoint got through: OFFBOARD is refused for want of one.
        assert signed.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == \
            M.MAV_RESULT_TEMPORARILY_REJECTED
        plain.streaming.clear()
        assert not [r for r in stack.log() if r.msg.get_type() in (
            "BA_DISTURBANCE", "SET_ATTITUDE_TARGET", "PARAM_SET")
            or r.msg.get_srcSystem() == 254]

        # The same frames, signed with the key.
        assert signed.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == M.MAV_RESULT_ACCEPTED
        t = signed.send(lambda mav: mav.param_set_send(1, 1, b"ATT_KAPPA", 0.07,
                                                       M.MAV_PARAM_TYPE_REAL32))
        assert signed.wait("PARAM_VALUE", t, lambda m: m.param_id == "ATT_KAPPA"
                           and abs(m.param_value - 0.07) < 1e-6) is not None
        signed.streaming.set()
        time.sleep(0.5)
        assert signed.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == M.MAV_RESULT_ACCEPTED
        assert signed.state() == (True, OFFBOARD)
        assert signed.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 3) == M.MAV_RESULT_ACCEPTED
        signed.streaming.clear()
        signed.send(lambda mav: mav.ba_disturbance_send(1, 0, 0, 0.3, [0.02, 0, 0], [0, 0, 0],
                                                        0))
        time.sleep(0.3)
        assert signed.state() == (True, HOLD)
        kinds = {r.msg.get_type() for r in stack.log() if r.msg.get_srcSystem() == 255}
        assert {"BA_DISTURBANCE", "SET_ATTITUDE_TARGET", "PARAM_SET"} <= kinds
    finally:
        signed.command(M.MAV_CMD_DO_SET_MODE, 1, 7, 0)
        signed.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0)
        t = signed.send(lambda mav: mav.param_set_send(1, 1, b"ATT_KAPPA", 0.075,
                                                       M.MAV_PARAM_TYPE_REAL32))
        signed.wait("PARAM_VALUE", t)
        signed.close()
        plain.close()


def test_the_key_file_is_private_and_its_timestamp_advances(
        signed_stack: tuple[LiveStack, Path]) -> None:
    stack, work = signed_stack
    path = work / "vehicle.key"
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert KeyFile.load(path).key == KEY

    def written() -> int:
        return int(path.read_text().split("\ntimestamp ")[1])

    first = written()
    time.sleep(6.0)  # more than the persist interval: written again, ahead of the clock
    assert written() > first and written() > now_timestamp()


# ----------------------------------------------------------------- gcs signing setup|remove
def gcs(*args: str) -> Any:
    return run_module("gcs", *args)


def test_gcs_signing_setup_change_and_remove(realtime_stack: Any, tmp_path: Path) -> None:
    vehicle_key = tmp_path / "vehicle.key"  # no key yet
    stack = realtime_stack(autopilot_args=["--signing-key", str(vehicle_key)])
    k1, k2 = tmp_path / "k1", tmp_path / "k2"
    r = gcs("signing", "setup", "--key-file", str(k1), *stack.connect)
    assert r.returncode == 0, r.stderr
    assert "system 1 signs with the key of" in r.stdout
    assert stat.S_IMODE(os.stat(k1).st_mode) == 0o600
    assert stat.S_IMODE(os.stat(vehicle_key).st_mode) == 0o600
    assert KeyFile.load(vehicle_key).key == KeyFile.load(k1).key

    r = gcs("param", "get", "ATT_KAPPA", *stack.connect)  # unsigned: unanswered
    assert r.returncode == 1 and "give --signing-key" in one_line_error(r)
    r = gcs("param", "get", "ATT_KAPPA", "--signing-key", str(k1), *stack.connect)
    assert r.returncode == 0 and r.stdout.split()[0] == "ATT_KAPPA"

    r = gcs("signing", "setup", "--key-file", str(k2), *stack.connect)  # not signed
    assert r.returncode == 1 and "did not take the SETUP_SIGNING" in one_line_error(r)
    assert KeyFile.load(vehicle_key).key == KeyFile.load(k1).key
    r = gcs("signing", "setup", "--key-file", str(k2), "--signing-key", str(k1),
            *stack.connect)
    assert r.returncode == 0, r.stderr
    assert KeyFile.load(vehicle_key).key == KeyFile.load(k2).key
    r = gcs("param", "get", "ATT_KAPPA", "--signing-key", str(k1), *stack.connect)
    assert r.returncode == 1  # the old key no longer works

    r = gcs("signing", "remove", *stack.connect)
    assert r.returncode == 2 and "needs --signing-key" in one_line_error(r)
    r = gcs("signing", "remove", "--signing-key", str(k2), *stack.connect)
    assert r.returncode == 0 and "no longer signs" in r.stdout, r.stderr
    assert KeyFile.load(vehicle_key).key is None
    r = gcs("param", "get", "ATT_KAPPA", *stack.connect)
    assert r.returncode == 0, r.stderr


def test_bad_signing_key_files_give_one_line(realtime_stack: Any, tmp_path: Path) -> None:
    bad = tmp_path / "bad.key"
    bad.write_text("key nothex\n")
    r = run_module("autopilot", "--signing-key", str(bad), "--no-log")
    assert r.returncode == 2 and "signing key" in one_line_error(r)
    r = gcs("arm", "--signing-key", str(tmp_path / "missing"), "--timeout", "0.5")
    assert r.returncode == 2 and "no such file" in one_line_error(r)


def test_gcs_signing_setup_on_a_vehicle_without_a_key_file(realtime_stack: Any,
                                                            tmp_path: Path) -> None:
    stack = realtime_stack()
    r = gcs("signing", "setup", "--key-file", str(tmp_path / "k"), *stack.connect)
    assert r.returncode == 1 and "not configured" in one_line_error(r), r.stderr
