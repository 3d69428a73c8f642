"""The in-process cost split of a lockstep step, for ``bench/bench_loop.py`` (no processes).

MAVLink encode/decode of one step's messages, the law and mixer, the physics; the real
autopilot's step without sockets; telemetry packed by pymavlink and by the fast codec.
"""

from __future__ import annotations

import asyncio
import math
import time
import timeit
from typing import Any

from airframe.vehicle import load_vehicle
from autopilot.controller import AttitudeController
from autopilot.law import BoundedLaw, Gains
from autopilot.streams import LinkKind, StreamTable
from mavlink_dialect import mavlink
from mavlink_dialect.links import BatchedLink, encode_frame, make_codec
from sitl.plant import Plant

WATCHED = (mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
           mavlink.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS,
           mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS)
"""What ``gcs fly`` asks for every loop (gcs/fly.py)."""


def cost_split() -> dict[str, float]:
    """In-process cost (us) of the pieces of one lockstep step."""
    vehicle = load_vehicle()
    law = BoundedLaw(Gains.paper())
    ctrl = AttitudeController(law, vehicle.geometry)
    plant = Plant(vehicle, init_euler_deg=(-28, 13, -23))
    sim, ap, gcs = make_codec(1, 25), make_codec(1, 1), make_codec(255, 190)
    s = plant.sample()
    hil = mavlink.MAVLink_hil_state_quaternion_message(1, [1, 0, 0, 0], 0, 0, 0, 0, 0, 488000,
                                                       0, 0, 0, 0, 0, 0, 0, 0)
    att = mavlink.MAVLink_attitude_quaternion_message(1, *s.q, *s.omega_rad_s, [0, 0, 0, 0])
    act = mavlink.MAVLink_hil_actuator_controls_message(1, [0.5] * 16, 129, 1)
    status = mavlink.MAVLink_ba_controller_status_message(1, [0, 0, 0], [0, 0, 0], 0, 0, 0.075,
                                                          0.1, 0.013, 0.013, 0.013, 0, 0, 1)
    sample_frames = hil.pack(sim) + att.pack(sim)
    act_frame = act.pack(ap)
    tele_frame = hil.pack(ap) + att.pack(ap) + status.pack(ap)
    n = 5000

    def per(fn: Any) -> float:
        return min(timeit.repeat(fn, number=n, repeat=3)) / n * 1e6

    cmd = vehicle.geometry.speeds_from_commands((0.77, 0.77, 0.77, 0.77))
    return {
        "encode (sim 2 + autopilot 4 msgs)": per(lambda: (hil.pack(sim), att.pack(sim),
                                                           act.pack(ap), hil.pack(ap),
                                                           att.pack(ap), status.pack(ap))),
        "decode (autopilot 2, sim 1)": per(lambda: (ap.parse_buffer(sample_frames),
                                                     sim.parse_buffer(act_frame))),
        "decode (ground station 3)": per(lambda: gcs.parse_buffer(tele_frame)),
        "law + mixer": per(lambda: ctrl.step(s.q, s.omega_rad_s, (1, 0, 0, 0), 4.59)),
        f"physics ({vehicle.physics_substeps} RK4 step(s)) + AHRS":
            per(lambda: (plant.advance(cmd), plant.sample())),
    }


class _Kept(BatchedLink):
    """A transport double that counts what it is given (no socket)."""

    def __init__(self, name: str) -> None:
        super().__init__(name, 1, 1)
        self.frames = 0

    def send_batch(self, frames: list[bytes]) -> None:
        self.frames += len(frames)

    def send_bytes(self, frame: bytes) -> None:
        self.frames += 1

    @property
    def connected(self) -> bool:
        return True


def autopilot_step_split(steps: int = 3000, watch: bool = True) -> dict[str, float]:
    """In-process cost (us) of the autopilot's lockstep step, without sockets.

    The real :class:`~autopilot.app.Autopilot` (not started) with a GCS link taking
    :data:`WATCHED` every loop (``watch``; else the default rates) and an offboard link at
    its default rates; each step feeds
    the simulator's frames of one period (HIL_SENSOR every other one, HIL_STATE_QUATERNION,
    ATTITUDE_QUATERNION) through the link's parser: decode, control step, actuators,
    streams and their batches.  The best chunk of 100 steps (us per step).
    """
    from airframe.vehicle import load_vehicle as load
    from autopilot.app import Autopilot, AutopilotConfig
    from mavlink_dialect import fastcodec

    async def run() -> dict[str, float]:
        ap = Autopilot(AutopilotConfig(vehicle=load(), lockstep=True))
        loop_us = round(ap.period_s * 1e6)
        gcs, api = _Kept("gcs"), _Kept("api")
        ap.ground.add(gcs, StreamTable(LinkKind.NORMAL, loop_period_us=loop_us))
        ap.ground.add(api, StreamTable(LinkKind.ONBOARD, loop_period_us=loop_us))
        for m in WATCHED if watch else ():
            ap.ground.table(gcs).set_rate_hz(m, math.inf)
        sim = _Kept("sim")
        ap.sim.link = sim  # type: ignore[assignment]
        ap.core.state.armed = True
        codec = make_codec(1, 25)
        parser = fastcodec.StreamParser(make_codec(1, 1))
        q = [0.99, 0.05, -0.08, 0.02]
        frames = []
        for k in range(steps):
            t = 1_000_000 + k * loop_us
            out = b""
            if k % 2 == 0:
                out += encode_frame(codec, mavlink.MAVLink_hil_sensor_message(
                    t, 0, 0, 0, 0, 0, 0, 0, 0, 0, 955.98, 0.0, 498.0, 11.8, 0x1A00, 0))
            out += encode_frame(codec, mavlink.MAVLink_hil_state_quaternion_message(
                t, q, 0.1, -0.2, 0.3, 473977420, 85455940, 498_000, 12, -3, 4, 12, 12, 5, -7,
                -998))
            out += encode_frame(codec, mavlink.MAVLink_attitude_quaternion_message(
                t // 1000, *q, 0.1, -0.2, 0.3, [0, 0, 0, 0]))
            frames.append(out)
        chunk = 100  # best chunk of steps: robust to a machine shared with other work
        t_parse = t_step = math.inf
        on = ap.sim.on_message
        for start in range(0, steps, chunk):
            t0 = time.perf_counter()
            msgs = [parser.parse(f) for f in frames[start:start + chunk]]
            t_parse = min(t_parse, (time.perf_counter() - t0) / len(msgs))
            t0 = time.perf_counter()
            for batch in msgs:
                for m in batch:
                    on(m)
                gcs.flush()
                api.flush()
            t_step = min(t_step, (time.perf_counter() - t0) / len(msgs))
        what = "gcs fly streams" if watch else "default streams"
        return {f"{what}: decode the simulator's frames": t_parse * 1e6,
                f"{what}: sample -> step, actuators, streams": t_step * 1e6,
                f"{what}: frames sent per step": (gcs.frames + api.frames + sim.frames) / steps}

    return asyncio.run(run())


def payload_split(steps: int = 5000) -> dict[str, float]:
    """Telemetry of one step on two links: pymavlink against payloads packed once (us).

    The four messages ``gcs fly`` asks for plus ATTITUDE_TARGET, built from the same
    fields, framed for a GCS link and an offboard link (each its own sequence numbers);
    bytes checked identical.  With ``BA_FASTCODEC=0`` there is no fast path to compare:
    no rows.
    """
    from mavlink_dialect import fastcodec

    if not fastcodec.ENABLED:
        return {}

    q = [0.99, 0.05, -0.08, 0.02]
    m = mavlink
    msgs = [m.MAVLink_hil_state_quaternion_message(123_456_789, q, 0.1, -0.2, 0.3, 473977420,
                                                   85455940, 498_000, 12, -3, 4, 12, 12, 5,
                                                   -7, -998),
            m.MAVLink_attitude_quaternion_message(123_456, *q, 0.1, -0.2, 0.3, [0, 0, 0, 0]),
            m.MAVLink_attitude_target_message(123_456, 7, q, 0.0, 0.0, 0.0, 0.58),
            m.MAVLink_ba_controller_status_message(123_456_789, [0.01, -0.02, 0.003],
                                                   [0.01, -0.02, 0.003], 0, 0, 0.075, 0.0123,
                                                   0.013158, 0.0131, 0.0133, 1e-5, 0, 760, 0),
            m.MAVLink_actuator_output_status_message(123_456_789, 4, [0.7] * 4 + [0.0] * 28)]
    fields = [(type(x), fastcodec.payload_packer(x.msgname), [getattr(x, f) for f in
                                                              x.fieldnames]) for x in msgs]
    links = [make_codec(1, 1), make_codec(1, 1)]
    fast_links = [make_codec(1, 1), make_codec(1, 1)]
    slow_frames = [encode_frame(c, cls(*v)) for c in links for cls, _, v in fields]
    fast_frames = [encode_frame(c, p) for c in fast_links
                   for p in [pk(*v) for _, pk, v in fields]]
    assert slow_frames == fast_frames, "bytes differ"

    def slow() -> None:
        built = [cls(*v) for cls, _, v in fields]
        for c in links:
            for x in built:
                encode_frame(c, x)

    def fast() -> None:
        built = [pk(*v) for _, pk, v in fields]
        for c in fast_links:
            for x in built:
                encode_frame(c, x)

    frame_payload = fastcodec.frame_payload
    shared_links = [make_codec(1, 1), make_codec(1, 1)]
    assert [frame_payload(c, p) for c in shared_links
            for p in [pk(*v) for _, pk, v in fields]] == slow_frames, "bytes differ"

    def shared() -> None:  # as ground_stations.send_streams frames them
        built = [pk(*v) for _, pk, v in fields]
        for c in shared_links:
            for x in built:
                frame_payload(c, x)

    s_us = min(timeit.repeat(slow, number=steps, repeat=5)) / steps * 1e6
    f_us = min(timeit.repeat(fast, number=steps, repeat=5)) / steps * 1e6
    h_us = min(timeit.repeat(shared, number=steps, repeat=5)) / steps * 1e6
    return {"5 messages x 2 links, pymavlink (build + encode)": s_us,
            "5 messages x 2 links, payloads packed once": f_us,
            "5 messages x 2 links, payloads, frame_payload": h_us,
            "ratio pymavlink / frame_payload": s_us / h_us}


def round_trips_us(n: int = 20000, frame_b: int = 200) -> dict[str, float]:
    """One frame there and back between two processes: shared-memory rings against TCP.

    The transport's own floor per lockstep step (no MAVLink, no event loop): a forked
    child echoes ``frame_b`` bytes, ``n`` times; blocking TCP over loopback, then the rings
    of :mod:`mavlink_dialect.shm_ring` with the spin of :mod:`mavlink_dialect.shm_link`
    (``sched_yield`` between looks).  Median of 5 chunks (us per round trip).
    """
    import mmap
    import os
    import socket
    import statistics

    from mavlink_dialect.shm_ring import ByteRing, segment_size, write_header

    frame = bytes(range(256))[:frame_b]
    chunks = 5
    per_chunk = max(1, n // chunks)
    total_b = chunks * per_chunk * frame_b  # the bytes each echo sends back, in all

    def timed(step: Any) -> float:
        per = []
        for _ in range(chunks):
            t0 = time.perf_counter()
            for _ in range(per_chunk):
                step()
            per.append((time.perf_counter() - t0) / per_chunk * 1e6)
        return statistics.median(per)

    # TCP over loopback
    lsock = socket.create_server(("127.0.0.1", 0))
    port = lsock.getsockname()[1]
    pid = os.fork()
    if pid == 0:  # the echo
        conn, _ = lsock.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        echoed = 0
        while echoed < total_b:  # bytes, not reads: TCP may split or join frames
            data = conn.recv(65536)
            if not data:  # the timing side is gone
                break
            conn.sendall(data)
            echoed += len(data)
        os._exit(0)
    sock = socket.create_connection(("127.0.0.1", port))
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def tcp_step() -> None:
        sock.sendall(frame)
        got = 0
        while got < frame_b:
            got += len(sock.recv(65536))

    tcp_us = timed(tcp_step)
    os.waitpid(pid, 0)
    sock.close()
    lsock.close()

    # shared memory
    cap = 1 << 16
    buf = memoryview(mmap.mmap(-1, segment_size(cap)))
    write_header(buf, os.getpid(), cap)
    pid = os.fork()
    if pid == 0:
        tx, rx = ByteRing(buf, 1, cap), ByteRing(buf, 0, cap)
        echoed = 0
        while echoed < total_b:
            while not rx.wait_readable(1.0, pause=os.sched_yield):
                pass
            data = rx.read()[0]
            tx.write(data)
            echoed += len(data)
        os._exit(0)
    tx, rx = ByteRing(buf, 0, cap), ByteRing(buf, 1, cap)

    def shm_step() -> None:
        tx.write(frame)
        got = 0
        while got < frame_b:
            while not rx.wait_readable(1.0, pause=os.sched_yield):
                pass
            got += len(rx.read()[0])

    shm_us = timed(shm_step)
    os.waitpid(pid, 0)
    return {"round trip, TCP loopback (blocking sockets)": tcp_us,
            "round trip, shared-memory rings (spin + sched_yield)": shm_us}
