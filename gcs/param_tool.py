"""``param list | get NAME | set NAME VALUE``: the MAVLink parameter protocol, as QGC speaks it.

``list`` sends PARAM_REQUEST_LIST, waits until the stream goes quiet, then asks for each
missing index with PARAM_REQUEST_READ; ``get`` reads one name; ``set`` reads the type first,
sends PARAM_SET and checks the PARAM_VALUE echo (a different value: refused, exit code 1,
with the vehicle's STATUSTEXT reason).  Every request is retried on silence.  Values travel
byte-wise (:mod:`mavlink_dialect.params_wire`).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from gcs.client import GcsClient
from gcs.command_tools import STATUSTEXT_GRACE_S, TextLog
from gcs.connection import vehicle_link
from gcs.shell import ToolError
from mavlink_dialect import mavlink
from mavlink_dialect.cliargs import UsageError
from mavlink_dialect.params_wire import (
    ParamType,
    decode_wire,
    encode_wire,
    param_name,
    param_value,
)

PARAM_TIMEOUT_S = 1.0
PARAM_RETRIES = 3
_M = mavlink


@dataclass(frozen=True, slots=True)
class ParamValue:
    """A decoded PARAM_VALUE."""

    name: str
    value: int | float
    type: int
    index: int
    count: int

    @property
    def type_name(self) -> str:
        """``INT32``, ``REAL32``, ..."""
        entry = _M.enums["MAV_PARAM_TYPE"].get(self.type)
        return entry.name.removeprefix("MAV_PARAM_TYPE_") if entry else f"type {self.type}"

    @property
    def text(self) -> str:
        """The value as a GCS shows it (float32 shortest form for REAL32)."""
        if isinstance(self.value, int):
            return str(self.value)
        import numpy as np  # float32's shortest form; numpy is not needed to import the tools

        return str(np.float32(self.value))


def param_from_message(msg: Any) -> ParamValue:
    """Decode PARAM_VALUE (byte-wise INT32, as PX4; other types shown as REAL32)."""
    return ParamValue(param_name(msg), param_value(msg), int(msg.param_type),
                      int(msg.param_index), int(msg.param_count))


async def _request(client: GcsClient, send: Callable[[], None],
                   match: Callable[[Any], bool], what: str) -> Any:
    """Send, wait for the matching PARAM_VALUE (or PARAM_ERROR), retried on silence."""
    for _ in range(PARAM_RETRIES):
        waiter = asyncio.create_task(client.wait_message("PARAM_VALUE", PARAM_TIMEOUT_S, match))
        error = asyncio.create_task(client.wait_message("PARAM_ERROR", PARAM_TIMEOUT_S, match))
        await asyncio.sleep(0)
        send()
        done, pending = await asyncio.wait({waiter, error},
                                           return_when=asyncio.FIRST_COMPLETED)
        for task in pending:
            task.cancel()
        for task in done:
            if task.exception() is None:
                return task.result()
    raise ToolError(f"no answer to {what} after {PARAM_RETRIES} tries")


def _by_name(name: str) -> Callable[[Any], bool]:
    return lambda m: param_name(m) == name


async def read_param(client: GcsClient, name: str) -> ParamValue:
    """PARAM_REQUEST_READ by name; ToolError if unknown or no answer."""
    def send() -> None:
        client.send(_M.MAVLink_param_request_read_message(
            client.target_system, client.target_component, name.encode(), -1))

    msg = await _request(client, send, _by_name(name), f"PARAM_REQUEST_READ {name}")
    if msg.get_type() == "PARAM_ERROR":
        raise ToolError(f"unknown parameter {name}")
    return param_from_message(msg)


async def list_params(client: GcsClient, *, quiet_s: float = 0.3) -> list[ParamValue]:
    """PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by index for the missing ones (as QGC)."""
    got: dict[int, ParamValue] = {}
    count: list[int] = []
    arrived = asyncio.Event()

    def take(msg: Any) -> None:
        p = param_from_message(msg)
        if 0 <= p.index < 65535:
            got[p.index] = p
            count.append(p.count)
            arrived.set()

    undo = client.subscribe("PARAM_VALUE", take)
    try:
        for _ in range(PARAM_RETRIES):  # the list itself, until something arrives
            client.send(_M.MAVLink_param_request_list_message(client.target_system,
                                                               client.target_component))
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(arrived.wait(), PARAM_TIMEOUT_S)
                break
        else:
            raise ToolError(f"no PARAM_VALUE after {PARAM_RETRIES} PARAM_REQUEST_LIST")
        while True:  # until the list goes quiet
            arrived.clear()
            try:
                await asyncio.wait_for(arrived.wait(), quiet_s)
            except TimeoutError:
                break
        total = max(count)
        for index in range(total):
            if index in got:
                continue

            def send(i: int = index) -> None:
                client.send(_M.MAVLink_param_request_read_message(
                    client.target_system, client.target_component, b"", i))

            await _request(client, send, lambda m, i=index: m.param_index == i,
                           f"PARAM_REQUEST_READ index {index}")
    finally:
        undo()
    return [got[i] for i in sorted(got)]


def param_value_arg(text: str, kind: int) -> int | float:
    """The VALUE of ``param set`` for a parameter of MAV_PARAM_TYPE ``kind``."""
    try:
        number = float(text)
    except ValueError:
        raise UsageError(f"not a number: {text!r}") from None
    if not math.isfinite(number):
        raise UsageError(f"not a finite number: {text!r}")
    if kind == ParamType.INT32:
        if not number.is_integer():
            raise UsageError(f"the parameter is an INT32: {text!r} is not an integer")
        return int(number)
    return number


async def set_param(client: GcsClient, name: str, text: str) -> tuple[ParamValue, bool,
                                                                       list[str]]:
    """PARAM_SET (type from a read first), then the echo.

    Returns ``(echo, accepted, statustexts)``; ``accepted`` is False when the echoed
    value is not the one asked for (the vehicle refused it).
    """
    current = await read_param(client, name)
    value = param_value_arg(text, current.type)
    if current.type in (ParamType.INT32, ParamType.REAL32):
        try:
            wire = encode_wire(value, ParamType(current.type))
        except ValueError as exc:
            raise UsageError(f"{name}: {exc}") from None
        wanted: int | float = decode_wire(wire, ParamType(current.type))
    else:
        import numpy as np

        wire = float(value)
        wanted = float(np.float32(value))
    texts = TextLog(client)
    try:
        def send() -> None:
            client.send(_M.MAVLink_param_set_message(
                client.target_system, client.target_component, name.encode(), wire,
                current.type))

        msg = await _request(client, send, _by_name(name), f"PARAM_SET {name}")
        await asyncio.sleep(STATUSTEXT_GRACE_S if texts.texts == [] else 0.0)
    finally:
        texts.close()
    if msg.get_type() == "PARAM_ERROR":
        raise ToolError(f"unknown parameter {name}")
    echo = param_from_message(msg)
    return echo, echo.value == wanted, texts.texts


def format_params(params: Sequence[ParamValue]) -> str:
    """Aligned ``NAME VALUE TYPE`` lines."""
    width = max((len(p.name) for p in params), default=4)
    vwidth = max((len(p.text) for p in params), default=5)
    return "\n".join(f"{p.name:<{width}}  {p.text:>{vwidth}}  {p.type_name}" for p in params)


async def cmd_param(args: argparse.Namespace) -> int:
    """``param list | get NAME | set NAME VALUE``."""
    async with vehicle_link(args) as client:
        if args.action == "list":
            params = await list_params(client)
            print(format_params(params))
            total = params[0].count if params else 0
            if len(params) < total:
                raise ToolError(f"got {len(params)} of {total} parameters")
            return 0
        if args.action == "get":
            print(format_params([await read_param(client, args.name)]))
            return 0
        echo, accepted, texts = await set_param(client, args.name, args.value)
        print(format_params([echo]))
        if not accepted:
            reason = next((t for t in texts if args.name in t), texts[0] if texts else None)
            print(f"refused: {args.name} stays {echo.text}"
                  + (f" ({reason})" if reason else ""))
            return 1
        return 0
