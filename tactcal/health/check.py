"""One health check's verdict: its name, ok / warn / fail, and what to do about it."""

from __future__ import annotations

import enum
from dataclasses import dataclass


class Status(enum.Enum):
    OK = "ok"
    WARN = "warn"  # a run may go on, but the operator should know
    FAIL = "fail"  # not healthy: a run would fail or be unsafe


@dataclass(frozen=True, slots=True)
class Check:
    """A judgement of one measured figure (``value`` against ``limit`` where it has them)."""

    name: str
    status: Status
    advice: str = ""  # what was found and what to do; empty when ok
    value: float | None = None
    limit: float | None = None


def advice(checks: list[Check], status: Status) -> list[str]:
    """The advice of the checks with ``status``, in order (doctor's problems or warnings)."""
    return [c.advice for c in checks if c.status is status]


class Judged:
    """What a health result's ``checks`` say: a base of the robot's and the sensor's."""

    checks: list[Check]

    @property
    def failed(self) -> bool:
        return any(c.status is Status.FAIL for c in self.checks)

    @property
    def problems(self) -> list[str]:
        return advice(self.checks, Status.FAIL)

    @property
    def warnings(self) -> list[str]:
        return advice(self.checks, Status.WARN)
