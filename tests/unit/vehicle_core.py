"""A vehicle core for the service tests, and messages as it decodes them from a GCS."""

from __future__ import annotations

from typing import Any

from airframe.vehicle import load_vehicle
from autopilot.clock import SampleClock
from autopilot.core import FlightCore
from autopilot.params import ParamStore
from autopilot.state import Sample
from mavlink_dialect.links import encode_frame, make_codec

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


