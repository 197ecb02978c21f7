"""What can go wrong with a recording, written or read."""

from __future__ import annotations

from tactcal.errors import DeviceError, InputError


class SessionError(InputError):
    """A recording that cannot be used as it is. One line; says what is readable."""

    def __init__(self, message: str, readable_ticks: int = 0) -> None:
        super().__init__(message)
        self.readable_ticks = readable_ticks


class RecordingError(DeviceError):
    """Writing the recording failed (disk full, file removed ...)."""


class EndOfRecording(DeviceError):
    """A replay driver reached the end of the recorded ticks (``replay://``)."""
