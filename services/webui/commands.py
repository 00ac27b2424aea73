"""Operator commands from the dashboard → bus requests (issue 20, DESIGN "Bus" table).

Pure: :func:`parse_command` turns the JSON body of ``POST /api/command`` into the target
vehicle id, the queryable's topic and its request message, or raises
:class:`CommandError` with the reason (the route answers 422 and sends nothing). Only the
operator's ops are allowed: the executor's ``load`` (a file path on the boat) is not a
dashboard command, nor is the vehicle's ``servo`` (the sampler is the executor's).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from common.messages import ExecutorCommand, Message, MessageError, VehicleCommand

EXECUTOR_OPS = ("start", "pause", "resume", "abort", "skip", "force")
VEHICLE_OPS = ("arm", "disarm", "mode")
TOPICS = {"executor": "executor/command", "vehicle": "vehicle/command"}
FIELDS = {"vehicle", "target", "op", "target_id", "outcome", "mode"}


class CommandError(ValueError):
    """The body is not a valid operator command."""


@dataclass(frozen=True)
class Command:
    """A checked operator command: query ``topic`` of ``vehicle`` with ``request``."""

    vehicle: str
    target: str
    op: str
    topic: str
    request: Message


def _int(body: Mapping[str, Any], key: str) -> int:
    v = body.get(key)
    if isinstance(v, bool) or not isinstance(v, int):
        raise CommandError(f"{key} must be an integer, got {v!r}")
    return v


def parse_command(body: Any, default_vehicle: str) -> Command:
    """The :class:`Command` of a ``POST /api/command`` JSON body (see docs/webui-api.md).

    ``vehicle`` defaults to ``default_vehicle``. Raises :class:`CommandError` for a body
    that is not an object, an unknown field, target or op, or a missing or bad argument."""
    if not isinstance(body, Mapping):
        raise CommandError("the body must be a JSON object")
    unknown = sorted(set(body) - FIELDS)
    if unknown:
        raise CommandError(f"unknown field(s) {', '.join(unknown)}")
    vehicle = body.get("vehicle") or default_vehicle
    if not isinstance(vehicle, str) or any(c in vehicle for c in "/*$?# "):
        raise CommandError(f"vehicle must be one vehicle id, got {vehicle!r}")
    target, op = body.get("target"), body.get("op")
    if target not in TOPICS:
        raise CommandError(f"target must be executor or vehicle, got {target!r}")
    ops = EXECUTOR_OPS if target == "executor" else VEHICLE_OPS
    if op not in ops:
        raise CommandError(f"op for the {target} must be one of {', '.join(ops)}, got {op!r}")
    try:
        request: Message
        if target == "executor":
            args: dict[str, Any] = {}
            if op == "skip":
                args["target_id"] = _int(body, "target_id")
            elif op == "force":
                args["outcome"] = body.get("outcome")
            request = ExecutorCommand(op=op, **args)
        else:
            mode = body.get("mode") if op == "mode" else None
            request = VehicleCommand(op=op, mode=mode)
        request.encode()  # validates ranges and literals (MessageError with the reason)
    except (MessageError, TypeError) as e:
        raise CommandError(str(e)) from e
    return Command(vehicle, target, op, TOPICS[target], request)
