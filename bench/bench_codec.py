"""The MAVLink frames of one control step: pymavlink against the fast codec (issue 15, item 1).

    python bench/bench_codec.py [--steps N]

Per step the simulator sends HIL_STATE_QUATERNION, HIL_SENSOR and ATTITUDE_QUATERNION, the
autopilot answers HIL_ACTUATOR_CONTROLS and streams ATTITUDE_QUATERNION, ATTITUDE_TARGET
and BA_CONTROLLER_STATUS.  Prints microseconds per step to encode those 7 frames and to
decode them (whole frames, and a byte stream cut by :class:`FrameSplitter`), each path
side by side, and checks the bytes are identical.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

from mavlink_dialect import fastcodec, mavlink
from mavlink_dialect.links import encode_frame, make_codec


def step_messages() -> list[Any]:
    """The 7 messages of one control step, with realistic field values."""
    m = mavlink
    q = [0.99, 0.05, -0.08, 0.02]
    return [
        m.MAVLink_hil_state_quaternion_message(123_456_789, q, 0.1, -0.2, 0.3, 473977420,
                                               85455940, 498_000, 12, -3, 4, 12, 12, 5, -7, -998),
        m.MAVLink_hil_sensor_message(123_456_789, 0, 0, 0, 0, 0, 0, 0, 0, 0, 955.98, 0.0,
                                     498.0, 11.8, 0x1A00, 0),
        m.MAVLink_attitude_quaternion_message(123_456, *q, 0.1, -0.2, 0.3, [0, 0, 0, 0]),
        m.MAVLink_hil_actuator_controls_message(123_456_789, [0.76, 0.77, 0.75, 0.78] + [0.0] * 12,
                                                129, 1),
        m.MAVLink_attitude_quaternion_message(123_456, *q, 0.1, -0.2, 0.3, [0, 0, 0, 0]),
        m.MAVLink_attitude_target_message(123_456, 0, q, 0.0, 0.0, 0.0, 0.58),
        m.MAVLink_ba_controller_status_message(123_456_789, [0.01, -0.02, 0.003],
                                               [0.01, -0.02, 0.003], 0, 0, 0.075, 0.0123,
                                               0.013158, 0.0131, 0.0133, 1e-5, 0, 760, 0),
    ]


def per_step_us(fn: Callable[[], None], steps: int) -> float:
    """Best of 5 runs of ``steps`` calls, microseconds per call."""
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(steps):
            fn()
        best = min(best, time.perf_counter() - t0)
    return best / steps * 1e6


def main() -> None:
    """Run the benchmark and print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=5000)
    args = p.parse_args()
    msgs = step_messages()
    slow_codec, fast_codec = make_codec(1, 1), make_codec(1, 1)
    frames = [encode_frame(slow_codec, msg) for msg in msgs]
    assert frames == [fastcodec.encode(fast_codec, msg) for msg in msgs], "bytes differ"
    stream = b"".join(frames)
    parser = make_codec(1, 1)
    splitter = fastcodec.FrameSplitter()

    def enc_slow() -> None:
        for msg in msgs:
            encode_frame(slow_codec, msg)

    def enc_fast() -> None:
        for msg in msgs:
            fastcodec.encode(fast_codec, msg)

    fields = [(type(msg), fastcodec.packer(msg.msgname), [getattr(msg, f) for f in msg.fieldnames])
              for msg in msgs]

    def build_slow() -> None:
        for cls, _, values in fields:
            encode_frame(slow_codec, cls(*values))

    def build_fast() -> None:
        for _, frame, values in fields:
            frame(fast_codec, *values)

    def dec_slow() -> None:
        for frame in frames:
            parser.decode(bytearray(frame))

    def dec_fast() -> None:
        for frame in frames:
            fastcodec.decode(frame)

    def parse_slow() -> None:
        parser.parse_buffer(stream)

    def parse_fast() -> None:
        for is_frame, piece in splitter.feed(stream):
            if not is_frame or fastcodec.decode(piece) is None:
                parser.parse_buffer(piece)

    print(f"{len(msgs)} frames per control step ({len(stream)} bytes), best of 5 x "
          f"{args.steps} steps; bytes identical")
    print(f"{'path':34s} {'pymavlink us':>13s} {'fast us':>9s} {'ratio':>7s}")
    total = [0.0, 0.0]
    for name, slow, fast in (("encode (pack, seq, CRC)", enc_slow, enc_fast),
                             ("build and encode (packer)", build_slow, build_fast),
                             ("decode whole frames", dec_slow, dec_fast),
                             ("parse a byte stream", parse_slow, parse_fast)):
        s, f = per_step_us(slow, args.steps), per_step_us(fast, args.steps)
        print(f"{name:34s} {s:13.1f} {f:9.1f} {s / f:6.1f}x")
        if name != "encode (pack, seq, CRC)" and name != "decode whole frames":
            total = [total[0] + s, total[1] + f]
    print(f"{'one step (build+encode, parse)':34s} {total[0]:13.1f} {total[1]:9.1f} "
          f"{total[0] / total[1]:6.1f}x")


if __name__ == "__main__":
    main()
