"""Fault plans: what to break, when, during ``mrta run --faults FILE.toml``.

A plan is a list of ``[[faults]]`` tables, each with a ``kind``, the tick ``at`` which it happens
(counted over the whole run: trial i's tick t is i x horizon + t) and, where it can be undone, the
tick ``until`` which it lasts:

==================  ===========================================================================
kind                what happens
==================  ===========================================================================
kill-hub            SIGKILL hub ``hub``; with ``until``, start it again then
stall-hub           SIGSTOP hub ``hub``; SIGCONT at ``until``
restart-router      SIGKILL the router, start a new one on the same port at once
restart-recorder    SIGKILL the recorder; a new one writes the next, linked segment from ``until``
                    (default: at once), stating the gap in its metadata
delay-link          hub ``hub``'s link to the router delays every byte by ``delay_ms`` until ``until``
drop-link           hub ``hub``'s link drops all traffic (stays open) until ``until``
cut-link            hub ``hub``'s link is cut (connections closed, new ones refused) until ``until``
==================  ===========================================================================

Link faults run through a TCP proxy (:mod:`comms.faults.proxy`) that the run puts between that hub and
the router from the start.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

HUB_KINDS = ("kill-hub", "stall-hub", "delay-link", "drop-link", "cut-link")
LINK_KINDS = ("delay-link", "drop-link", "cut-link")


class Fault(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    kind: Literal["kill-hub", "stall-hub", "restart-router", "restart-recorder", "delay-link", "drop-link",
                  "cut-link"]
    at: int = Field(ge=0)
    until: int | None = Field(None, ge=0)
    hub: int | None = Field(None, ge=1)
    delay_ms: float | None = Field(None, gt=0, allow_inf_nan=False, strict=False)

    @model_validator(mode="after")
    def _consistent(self) -> Fault:
        if (self.kind in HUB_KINDS) != (self.hub is not None):
            raise ValueError(f"{self.kind} {'needs' if self.kind in HUB_KINDS else 'takes no'} 'hub'")
        if (self.kind == "delay-link") != (self.delay_ms is not None):
            raise ValueError("delay_ms goes with delay-link, and delay-link needs it")
        if self.until is not None and self.until <= self.at:
            raise ValueError(f"until ({self.until}) must come after at ({self.at})")
        if self.kind == "stall-hub" and self.until is None:
            raise ValueError("stall-hub needs 'until' (a stopped process never continues otherwise)")
        return self


class FaultPlan(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    faults: list[Fault] = []

    def check_hubs(self, hubs: int) -> None:
        for f in self.faults:
            if f.hub is not None and f.hub > hubs:
                raise ValueError(f"fault {f.kind} at tick {f.at}: hub {f.hub} does not exist (hubs are 1..{hubs})")

    def proxied_hubs(self) -> set[int]:
        return {f.hub for f in self.faults if f.kind in LINK_KINDS and f.hub is not None}


def load_plan(path: str | Path) -> FaultPlan:
    from world import files
    from world.config import ConfigError

    data = files.parse(files.read_text(path, "fault plan", ConfigError), path, "fault plan", ConfigError)
    try:
        return FaultPlan.model_validate(data)
    except ValidationError as e:
        first = e.errors()[0]
        where = ".".join(str(p) for p in first["loc"])[:80]
        raise ConfigError(f"fault plan {path}: {where}: {first['msg']}") from None
