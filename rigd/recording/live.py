"""``rigd run --live``: the log's channels, live, on a Foxglove WebSocket server.

It runs in the log writer process, not the daemon: the writer already has every
record, encoded as the MCAP file gets it, so the live view costs the control
path nothing, and the SDK's server threads inherit the writer's nice.
Messages arrive in the writer's batches (every 50 ms). The server binds
127.0.0.1 only: reach it from another machine through an SSH tunnel
(``ssh -L 8765:127.0.0.1:8765 bench-pc``), never an open port next to a motor.

foxglove-sdk is optional (``pip install 'rigd[live]'``).
"""

from __future__ import annotations

import json
import logging
from typing import Any

from rigd.errors import LogError

HOST = "127.0.0.1"
DEFAULT_PORT = 8765


class LiveView:
    """A Foxglove WebSocket server publishing ``channels`` (topic → JSON schema)."""

    def __init__(self, channels: dict[str, dict[str, Any]], port: int) -> None:
        try:
            import foxglove
        except ImportError:
            raise LogError("--live: needs foxglove-sdk: pip install 'rigd[live]'") from None
        foxglove.set_log_level(logging.ERROR)  # its stderr is the daemon's JSON log
        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(
                name="rigd", host=HOST, port=port, context=self._context
            )
        except Exception as exc:  # the SDK raises its own error types (port in use, ...)
            raise LogError(f"--live: cannot serve on {HOST}:{port}: {exc}") from None
        self.port = self._server.port
        self._channels = {
            topic: foxglove.Channel(
                topic,
                schema=foxglove.Schema(
                    name=topic.rsplit("/", 1)[1],
                    encoding="jsonschema",
                    data=json.dumps(schema).encode(),
                ),
                message_encoding="json",
                context=self._context,
            )
            for topic, schema in channels.items()
        }

    def publish(self, topic: str, log_time_ns: int, data: bytes) -> None:
        self._channels[topic].log(data, log_time=log_time_ns)

    def close(self) -> None:
        self._server.stop()
