"""`rigd run --live`: the log's channels on a Foxglove WebSocket server, 127.0.0.1 only.

The real daemon against `rigd sim` over a pty, and a WebSocket client speaking
the Foxglove protocol (advertise, subscribe, binary message data) to it.
"""

from __future__ import annotations

import asyncio
import json
import socket
import struct
from pathlib import Path
from typing import Any

import pytest
import websockets
from mcap.reader import make_reader
from ptykit import Daemon, device, rigd, sim

from logcheck import only_log

MESSAGE_DATA = 0x01  # the protocol's binary opcode: subscription u32, log time u64, payload


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def _listen(port: int, topics: list[str], n: int) -> tuple[list[str], list[Any]]:
    """Connect, take the advertised topics, subscribe to ``topics``; the first
    ``n`` messages as (topic, log time, payload)."""
    async with websockets.connect(
        f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"]
    ) as ws:
        advertised: dict[str, int] = {}
        while not advertised:
            msg = json.loads(await ws.recv())
            if msg["op"] == "advertise":
                advertised = {c["topic"]: c["id"] for c in msg["channels"]}
        subs = [{"id": k, "channelId": advertised[t]} for k, t in enumerate(topics)]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        got: list[Any] = []
        while len(got) < n:
            msg = await ws.recv()
            if isinstance(msg, bytes) and msg[0] == MESSAGE_DATA:
                _, sub, log_time = struct.unpack_from("<BIQ", msg)
                got.append((topics[sub], log_time, bytes(msg[13:])))
        return sorted(advertised), got


def _listening_addresses(port: int) -> set[str]:
    """Local addresses with a TCP socket listening on ``port`` (from /proc/net)."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, hex_port = local.split(":")
            if state == "0A" and int(hex_port, 16) == port:  # 0A: LISTEN
                found.add(addr)
    return found


@pytest.mark.realtime
def test_live_publishes_the_logs_channels_on_localhost_only(tmp_path: Path) -> None:
    """`--live PORT`: a Foxglove client sees the MCAP file's channels advertised,
    and the 300 messages it receives on /rigd/cycle and /rigd/event are in the file,
    byte for byte at the same log times; the server listens on 127.0.0.1 and nowhere else."""
    port = free_port()
    with device(sim()) as dev:
        args = ["--port", dev.port, "--duration", "8", "--log-dir", str(tmp_path)]
        with Daemon([*args, "--live", str(port)]) as daemon:
            daemon.wait_for(lambda rec: rec.get("event") == "live view")
            assert _listening_addresses(port) == {"0100007F"}  # 127.0.0.1
            advertised, got = asyncio.run(_listen(port, ["/rigd/cycle", "/rigd/event"], 300))
            assert daemon.wait() == 0
    with open(only_log(tmp_path), "rb") as f:
        reader = make_reader(f)
        recorded = sorted(c.topic for c in reader.get_summary().channels.values())
        written = {(ch.topic, m.log_time, m.data) for _, ch, m in reader.iter_messages()}
    assert advertised == recorded
    assert all(item in written for item in got)
    assert any(json.loads(data).get("state") for t, _, data in got if t == "/rigd/cycle")


def test_live_on_a_port_in_use_is_one_line_and_exit_2(tmp_path: Path) -> None:
    """`--live PORT` with the port taken: exit 2, one line naming --live, no log file."""
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = rigd(
            "--port", "sim", "--duration", "2", "--log-dir", str(tmp_path), "--live", str(port)
        )
    assert r.returncode == 2, r.stderr[-2000:]
    errors = [line for line in r.stderr.splitlines() if line.startswith("rigd:")]
    assert len(errors) == 1 and "--live" in errors[0] and str(port) in errors[0]
    assert not list(tmp_path.glob("*.mcap"))
