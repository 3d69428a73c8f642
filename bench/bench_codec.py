"""The MAVLink frames of one control step: pymavlink against the fast codec (issue 15, item 1).

    python bench/bench_codec.py [--steps N]

Per step the simulator sends HIL_STATE_QUATERNION, HIL_SENSOR and ATTITUDE_QUATERNION, the
autopilot answers HIL_ACTUATOR_CONTROLS and streams ATTITUDE_QUATERNION, ATTITUDE_TARGET
and BA_CONTROLLER_STATUS.  Prints microseconds per step (wall, and CPU time of this
process) to encode those 7 frames and to decode them (whole frames, and the byte stream
through :class:`~mavlink_dialect.fastcodec.StreamParser`), pymavlink's path (what the stack
does with ``BA_FASTCODEC=0``: the message class, ``msg.pack``, ``MAVLink.decode`` and
``parse_buffer``) beside the fast one, with the load average; checks the bytes and the
decoded fields are identical first.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

from mavlink_dialect import fastcodec, mavlink
from mavlink_dialect.links import make_codec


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


def per_step_us(paths: tuple[Callable[[], None], ...], steps: int,
                rounds: int) -> list[tuple[float, float]]:
    """Microseconds per call of each path, wall and CPU, best of ``rounds`` x ``steps``.

    The paths take turns round by round, so that both meet the same load; the best round
    is the one least disturbed by other processes.
    """
    best = [[float("inf"), float("inf")] for _ in paths]
    for _ in range(rounds):
        for fn, b in zip(paths, best, strict=True):
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(steps):
                fn()
            b[0] = min(b[0], time.perf_counter() - t0)
            b[1] = min(b[1], time.process_time() - c0)
    return [(w / steps * 1e6, c / steps * 1e6) for w, c in best]


def load_average() -> str:
    """The 1-minute load average (``/proc/loadavg``), or "?"."""
    try:
        with open("/proc/loadavg", encoding="ascii") as f:
            return f.read().split()[0]
    except OSError:
        return "?"


def main() -> None:
    """Run the benchmark and print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1000, help="calls per round (default 1000)")
    p.add_argument("--rounds", type=int, default=15, help="rounds, best taken (default 15)")
    args = p.parse_args()
    if not fastcodec.CODECS:
        raise SystemExit("bench_codec: the fast codec is off (BA_FASTCODEC=0)")
    msgs = step_messages()
    slow_codec, fast_codec = make_codec(1, 1), make_codec(1, 1)
    frames = []
    for msg in msgs:
        frame = bytes(msg.pack(slow_codec))
        slow_codec.seq = (slow_codec.seq + 1) % 256
        assert fastcodec.encode(fast_codec, msg) == frame, f"{msg.get_type()}: bytes differ"
        fast, slow = fastcodec.decode(frame), make_codec(1, 1).decode(bytearray(frame))
        assert fast is not None and fast.to_dict() == slow.to_dict(), "decoded fields differ"
        frames.append(frame)
    stream = b"".join(frames)
    parser = make_codec(1, 1)
    fast_parser = fastcodec.StreamParser(make_codec(1, 1))
    assert [m.to_dict() for m in fast_parser.parse(stream)] == \
        [m.to_dict() for m in make_codec(1, 1).parse_buffer(stream)], "parsed streams differ"

    def enc_slow() -> None:
        for msg in msgs:
            msg.pack(slow_codec)
            slow_codec.seq = (slow_codec.seq + 1) % 256

    def enc_fast() -> None:
        for msg in msgs:
            fastcodec.encode(fast_codec, msg)

    fields = [(type(msg), fastcodec.packer(msg.msgname), [getattr(msg, f) for f in msg.fieldnames])
              for msg in msgs]

    def build_slow() -> None:
        for cls, _, values in fields:
            cls(*values).pack(slow_codec)
            slow_codec.seq = (slow_codec.seq + 1) % 256

    def build_fast() -> None:
        for _, frame, values in fields:
            frame(fast_codec, *values)

    payloads = [(fastcodec.payload_packer(cls.msgname), values) for cls, _, values in fields]
    frame_payload = fastcodec.frame_payload
    by_packer, by_payload = make_codec(1, 1), make_codec(1, 1)
    assert [frame(by_packer, *values) for _, frame, values in fields] == frames, "bytes differ"
    assert [frame_payload(by_payload, payload(*values)) for payload, values in payloads] == \
        frames, "bytes differ"

    def payload_fast() -> None:
        for payload, values in payloads:
            frame_payload(fast_codec, payload(*values))

    def dec_slow() -> None:
        for frame in frames:
            parser.decode(bytearray(frame))

    def dec_fast() -> None:
        for frame in frames:
            fastcodec.decode(frame)

    def parse_slow() -> None:
        parser.parse_buffer(stream)

    def parse_fast() -> None:
        fast_parser.parse(stream)

    print(f"{len(msgs)} frames per control step ({len(stream)} bytes), best of {args.rounds} "
          f"x {args.steps} steps; bytes and fields identical; load average {load_average()}")
    print(f"{'path':31s} {'pymavlink us':>12s} {'(cpu)':>7s} {'fast us':>8s} {'(cpu)':>6s} "
          f"{'ratio':>6s}")
    total = [0.0, 0.0, 0.0, 0.0]
    for name, slow, fast in (("encode built messages", enc_slow, enc_fast),
                             ("build and encode (packer)", build_slow, build_fast),
                             ("build a Payload, frame_payload", build_slow, payload_fast),
                             ("decode whole frames", dec_slow, dec_fast),
                             ("parse a byte stream", parse_slow, parse_fast)):
        (s, s_cpu), (f, f_cpu) = per_step_us((slow, fast), args.steps, args.rounds)
        print(f"{name:31s} {s:12.1f} {s_cpu:7.1f} {f:8.1f} {f_cpu:6.1f} {s / f:5.1f}x")
        if name in ("build and encode (packer)", "parse a byte stream"):
            total = [total[0] + s, total[1] + s_cpu, total[2] + f, total[3] + f_cpu]
    print(f"{'one step (build+encode, parse)':31s} {total[0]:12.1f} {total[1]:7.1f} "
          f"{total[2]:8.1f} {total[3]:6.1f} {total[0] / total[2]:5.1f}x (cpu "
          f"{total[1] / total[3]:.1f}x)")


if __name__ == "__main__":
    main()
