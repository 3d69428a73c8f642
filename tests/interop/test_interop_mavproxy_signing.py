"""MAVProxy's signing module against the autopilot's MAVLink 2 signing (``--signing-key``).

MAVProxy (driven through its standard input, as in ``test_interop_mavproxy``) provisions
the vehicle with ``signing setup PASSPHRASE`` (the key is SHA-256 of the passphrase),
then commands it signed; a plain unsigned pymavlink ground station on the same link is
ignored; ``signing remove`` switches signing off again.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from live_stack import LiveStack
from test_interop_mavproxy import MavProxy

import mavlink_dialect
from mavlink_dialect import mavlink as M
from mavlink_dialect.signing import KeyFile, passphrase_key
from sitl.processes import free_udp_port

pytestmark = pytest.mark.timeout(90)
PASSPHRASE = "correct-horse-battery"


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[tuple[LiveStack, MavProxy, Path]]:
    port = free_udp_port()
    key_file = tmp_path / "vehicle.key"
    stack = mavproxy = None
    try:
        stack = LiveStack(gcs_port=port, autopilot_args=["--signing-key", str(key_file)],
                          sim_args=["--altitude-m", "100"])
        mavproxy = MavProxy(port, tmp_path)
        yield stack, mavproxy, key_file
    finally:
        for part in (mavproxy, stack):
            if part is not None:
                part.close()


def _unsigned_arm_is_ignored(port: int) -> bool:
    """An unsigned ARM from another ground station gets no COMMAND_ACK."""
    mavlink_dialect.install_as_pymavlink_dialect()
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}",
                                      dialect=mavlink_dialect.DIALECT_NAME,
                                      source_system=254, source_component=190)
    try:
        for attempt in range(3):
            conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, attempt,
                                       1, 0, 0, 0, 0, 0, 0)
            if conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.7) is not None:
                return False
        return True
    finally:
        conn.close()


def test_mavproxy_signing_setup_commands_and_remove(
        rig: tuple[LiveStack, MavProxy, Path]) -> None:
    stack, mp, key_file = rig
    mp.expect(r"Detected vehicle 1:1", 10.0)
    mark = mp.cmd(f"signing setup {PASSPHRASE}")
    mp.expect(r"Sent secret_key", 5.0, mark)
    mp.expect(r"Signing: key set, signing on", 5.0, mark)
    assert KeyFile.load(key_file).key == passphrase_key(PASSPHRASE)

    assert _unsigned_arm_is_ignored(stack.gcs_local_port())
    mark = mp.cmd("arm throttle")
    mp.expect(r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", 5.0, mark)
    mark = mp.cmd("disarm force")
    mp.expect(r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", 5.0, mark)

    mark = mp.cmd("signing remove")
    mp.expect(r"Removed signing", 5.0, mark)
    deadline = time.monotonic() + 5.0
    while KeyFile.load(key_file).key is not None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert KeyFile.load(key_file).key is None
    mark = mp.cmd("arm throttle")  # unsigned both ways again
    mp.expect(r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", 5.0, mark)
    mark = mp.cmd("disarm force")
    mp.expect(r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", 5.0, mark)
