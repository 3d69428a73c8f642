"""SETUP_SIGNING called directly with decoded messages (no sockets), and the frame check."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vehicle_core import from_gcs, make_core

from autopilot.services import Services
from autopilot.services.effects import Text
from mavlink_dialect import mavlink as M
from mavlink_dialect.links import make_codec
from mavlink_dialect.signing import ACCEPT, DROP, KeyFile, LinkSigning

KEY = bytes(range(32))


def setup(key: bytes, target: int = 1) -> Any:
    return from_gcs(M.MAVLink_setup_signing_message(target, 1, key, 0))


def texts(effects: list[Any]) -> list[str]:
    return [e.text for e in effects if isinstance(e, Text)]


def test_without_a_key_file_setup_signing_is_refused_with_a_reason() -> None:
    services = Services(make_core(), persistent_params=False)
    assert "not configured" in texts(services.handle(setup(KEY)))[0]


def test_provision_refuse_unsigned_change_then_remove(tmp_path: Path) -> None:
    services = Services(make_core(), persistent_params=False)
    keys = services.signing.keys = KeyFile.load(tmp_path / "k")
    assert services.handle(setup(KEY, target=7)) == []  # another vehicle's
    assert texts(services.handle(setup(KEY))) == ["Signing: key set, signing on"]
    assert keys.key == KEY and KeyFile.load(tmp_path / "k").key == KEY
    assert "must be signed" in texts(services.handle(setup(bytes(32))))[0]
    assert keys.key == KEY
    signed = LinkSigning(KeyFile(tmp_path / "gcs", KEY)).encode(make_codec(255, 190),
                                                                M.MAVLink_setup_signing_message(
                                                                    1, 1, bytes(32), 0))
    msg = make_codec(1, 1).parse_buffer(signed)[0]
    assert LinkSigning(keys).check(msg) == ACCEPT and msg.get_signed()
    assert texts(services.handle(msg)) == ["Signing: key removed, signing off"]
    assert keys.key is None and KeyFile.load(tmp_path / "k").key is None


def test_a_failed_key_write_leaves_the_key_unchanged(tmp_path: Path) -> None:
    services = Services(make_core(), persistent_params=False)
    blocker = tmp_path / "file"
    blocker.write_text("")
    keys = services.signing.keys = KeyFile(blocker / "k")  # its directory is a file
    assert "cannot write" in texts(services.handle(setup(KEY)))[0]
    assert keys.key is None
    assert LinkSigning(keys).check(setup(KEY)) == ACCEPT  # no key: everything passes
    keys.key = KEY
    assert LinkSigning(keys).check(setup(KEY)) == DROP


def test_a_frame_accepted_on_one_link_is_a_replay_on_every_other(tmp_path: Path) -> None:
    """The streams' timestamps are the key file's: the vehicle's UDP links and its Zenoh
    link share them, so a signed command seen on one cannot be replayed on another."""
    keys = KeyFile(tmp_path / "vehicle", KEY)
    udp, zenoh = LinkSigning(keys, 0), LinkSigning(keys, 2)
    frame = LinkSigning(KeyFile(tmp_path / "gcs", KEY), 7).encode(
        make_codec(255, 190), M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))

    def parse() -> Any:
        return make_codec(1, 1).parse_buffer(frame)[0]

    assert udp.check(parse()) == ACCEPT
    assert zenoh.check(parse()) == DROP and zenoh.dropped["replay"] == 1
    assert udp.check(parse()) == DROP and udp.dropped["replay"] == 1
    assert udp.streams is zenoh.streams is keys.streams and keys.streams == {
        (7, 255, 190): int.from_bytes(frame[-12:-6], "little")}
