"""The WebSocket message protocol of the ground control station (documented in docs/gcs.md).

Every client message is one JSON object with a ``type``. :class:`CommandParser` is the pydantic
validator for one flight's limits (roll bound, airspeed range, squad size): it turns a frame into a
command or one line that says what is wrong with it.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, model_validator

from fwflock.config import TIME_FACTORS, SimConfig


class _Message(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


class Level(_Message):
    """Wings level: the leader's roll setpoint to 0."""

    type: Literal["level"]


class Join(_Message):
    """Spawn a follower around the leader."""

    type: Literal["join"]


class Reset(_Message):
    """Start the flight over."""

    type: Literal["reset"]


class TakeControl(_Message):
    """This page takes the stick: granted when nobody holds it (or its holder went silent), refused
    while another page holds it unless ``force`` is true; the holder is told either way."""

    type: Literal["take_control"]
    force: bool = False


class Release(_Message):
    """The holder hands the stick back: nobody holds it, and the failsafe follows after the timeout."""

    type: Literal["release"]


class Heartbeat(_Message):
    """The holder's page is alive; a holder silent for ``GcsConfig.stick_timeout`` gets the failsafe."""

    type: Literal["heartbeat"]


class Pause(_Message):
    type: Literal["pause"]
    paused: bool


MESSAGE_TYPES = (
    "setpoint", "level", "join", "leave", "pause", "reset", "time_factor", "controller", "take_control", "release",
    "heartbeat",
)  # fmt: skip


class CommandParser:
    """The validator of every client message for a flight with these limits.

    ``parse(text)`` gives ``(command, None)`` or ``(None, one-line error)``; NaN and Infinity are not
    JSON here, and a field out of range is named with its accepted range.
    """

    def __init__(self, sim: SimConfig, max_followers: int, controllers: tuple[str, ...]) -> None:
        r_bd = round(math.degrees(sim.roll_bound), 9)
        factors = tuple(int(f) for f in TIME_FACTORS)
        self.ranges = {
            "roll_deg": f"in [{-r_bd:g}, {r_bd:g}] deg",
            "airspeed": f"in [{sim.v_min:g}, {sim.v_max:g}] m/s",
            "id": f"in 0..{max_followers - 1}",
            "value": "one of " + ", ".join(map(str, factors)),
            "name": "one of " + ", ".join(controllers),
            "paused": "true or false",
            "force": "true or false",
        }

        class Setpoint(_Message):
            """The leader's roll [deg] and/or airspeed [m/s] setpoints."""

            type: Literal["setpoint"]
            roll_deg: Annotated[float, Field(ge=-r_bd, le=r_bd)] | None = None
            airspeed: Annotated[float, Field(ge=sim.v_min, le=sim.v_max)] | None = None

            @model_validator(mode="after")
            def _roll_or_airspeed(self) -> Setpoint:
                if self.roll_deg is None and self.airspeed is None:
                    raise ValueError("give roll_deg, airspeed or both")
                return self

        class Leave(_Message):
            """Remove follower ``id`` (default: the one that joined last)."""

            type: Literal["leave"]
            id: Annotated[int, Field(ge=0, le=max_followers - 1)] | None = None

        class TimeFactor(_Message):
            type: Literal["time_factor"]
            value: Literal[factors]  # type: ignore[valid-type]

        class Controller(_Message):
            type: Literal["controller"]
            name: Literal[controllers]  # type: ignore[valid-type]

        union = (
            Setpoint
            | Level
            | Join
            | Leave
            | Pause
            | Reset
            | TimeFactor
            | Controller
            | TakeControl
            | Release
            | Heartbeat
        )
        self.adapter = TypeAdapter(Annotated[union, Field(discriminator="type")])

    def parse(self, text: str) -> tuple[BaseModel | None, str | None]:
        try:
            return self.adapter.validate_json(text), None
        except ValidationError as err:
            return None, self._one_line(err)

    def _one_line(self, err: ValidationError) -> str:
        e = err.errors()[0]
        kind, loc = e["type"], [str(p) for p in e["loc"] if not str(p).startswith("function-")]
        if kind == "json_invalid":
            return "malformed JSON: " + str(e.get("ctx", {}).get("error", e["msg"]))
        if kind in ("dict_type", "model_attributes_type", "model_type") and len(loc) <= 1:
            return "a message must be a JSON object with a 'type'"
        if kind == "union_tag_not_found":
            return "a message needs a 'type' field, one of " + ", ".join(MESSAGE_TYPES)
        if kind == "union_tag_invalid":
            return f"unknown message type {e['ctx']['tag']}; accepted: " + ", ".join(MESSAGE_TYPES)
        where = ".".join(loc) or "message"
        if kind == "extra_forbidden":
            return f"{where}: unknown field"
        field = loc[-1] if len(loc) > 1 else ""
        if field in self.ranges and kind != "missing":
            return f"{where} must be {self.ranges[field]} (got {e.get('input')!r})"
        return f"{where}: {e['msg']}"


__all__ = ["MESSAGE_TYPES", "CommandParser"]
