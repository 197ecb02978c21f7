"""``--foxglove``: the run live over Foxglove's WebSocket protocol, the recording's channels.

The recorder hands every channel it registers and every message it writes to a
:class:`FoxgloveView` too (from its writer thread, never the control loop's): the same
topics, ROS 2 message schemas and CDR bytes as the MCAP file, so Foxglove's 3D panel shows the
arm, the pad, the contact and the estimate converging while the arm moves, with the layout
that opens the recording afterwards. The server is ``foxglove-sdk``'s (an optional extra:
``pip install 'tactcal[foxglove]'``); it listens on loopback unless told otherwise.
"""

from __future__ import annotations

from typing import Any, Protocol

from tactcal.errors import InputError

DEFAULT_PORT = 8765  # Foxglove's own default for a WebSocket connection
MAX_PORT = 65535


class LiveView(Protocol):
    """What the recorder feeds: its channels once, then each message as it is written."""

    def add_channel(self, topic: str, schema_name: str, schema_encoding: str,
                    schema_data: bytes, message_encoding: str, metadata: dict[str, str]) -> None:
        ...

    def log(self, topic: str, log_time_ns: int, data: bytes) -> None:
        ...


def parse_address(text: str) -> tuple[str, int]:
    """``PORT`` or ``HOST:PORT`` (port 0: the system picks one) -> (host, port)."""
    host, _, port_text = text.rpartition(":")
    host = host.strip("[]") or "127.0.0.1"
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not 0 <= port <= MAX_PORT:
        raise InputError(f"--foxglove-address {text!r}: give PORT or HOST:PORT, a port 0 to "
                         f"{MAX_PORT} (0: any free one)")
    return host, port


class FoxgloveView:
    """A Foxglove WebSocket server with one channel per recorded topic."""

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                 name: str = "tactcal") -> None:
        try:
            import foxglove
        except ImportError:
            raise InputError("--foxglove needs the foxglove extra: pip install "
                             "'tactcal[foxglove]'") from None
        self._foxglove = foxglove
        self._context = foxglove.Context()  # our channels only, not the SDK's global ones
        try:
            self._server = foxglove.start_server(name=name, host=host, port=port,
                                                 context=self._context)
        except Exception as exc:  # the SDK's own error for a port in use or a bad host
            raise InputError(f"--foxglove: cannot serve on {host}:{port}: {exc}") from None
        self.host = host
        self._channels: dict[str, Any] = {}

    @property
    def port(self) -> int:
        return int(self._server.port)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def add_channel(self, topic: str, schema_name: str, schema_encoding: str,
                    schema_data: bytes, message_encoding: str, metadata: dict[str, str]) -> None:
        if topic in self._channels:  # a second recorder of the run (one that was set aside):
            return  # the channel a client may have subscribed to stays
        schema = self._foxglove.Schema(name=schema_name, encoding=schema_encoding,
                                       data=schema_data)
        self._channels[topic] = self._foxglove.Channel(
            topic, schema=schema, message_encoding=message_encoding, context=self._context,
            metadata={k: v for k, v in metadata.items() if v})

    def log(self, topic: str, log_time_ns: int, data: bytes) -> None:
        self._channels[topic].log(data, log_time=log_time_ns)

    def close(self) -> None:
        for ch in self._channels.values():
            ch.close()
        self._server.stop()
