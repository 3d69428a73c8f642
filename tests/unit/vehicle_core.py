"""A vehicle core for the service tests, and messages as it decodes them from a GCS."""

from __future__ import annotations

from typing import Any

from airframe.vehicle import load_vehicle
from autopilot.clock import SampleClock
from autopilot.core import FlightCore
from autopilot.params import ParamStore
from autopilot.state import Sample
from mavlink_dialect.links import BatchedLink, encode_frame, make_codec

GCS = make_codec(255, 190)


def from_gcs(msg: Any) -> Any:
    """``msg`` as the vehicle decodes it from a ground station (system 255, comp 190)."""
    return make_codec(1, 1).parse_buffer(encode_frame(GCS, msg))[0]


def make_core() -> FlightCore:
    vehicle = load_vehicle()
    clock = SampleClock()
    clock.set_us(1_000_000)
    return FlightCore(vehicle, ParamStore.for_vehicle(hover_thrust=0.5), clock, system_id=1,
                      component_id=1, lockstep=True)


def with_sample(core: FlightCore, q: tuple[float, float, float, float] = (1.0, 0, 0, 0)) -> None:
    core.state.sample = Sample(q, (0.0, 0.0, 0.0), core.now_us, core.now_us)
    core.state.sim_connected = True


class KeptLink(BatchedLink):
    """A transport double that keeps every frame (a ground station or the simulator)."""

    def __init__(self, name: str) -> None:
        super().__init__(name, 1, 1)
        self.frames: list[bytes] = []

    def send_batch(self, frames: list[bytes]) -> None:
        self.frames.extend(frames)

    def send_bytes(self, frame: bytes) -> None:
        self.frames.append(frame)

    @property
    def connected(self) -> bool:
        return True

    def messages(self) -> list[Any]:
        codec = make_codec(255, 190)
        return [m for f in self.frames for m in codec.parse_buffer(f) or ()]
