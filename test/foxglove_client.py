"""A Foxglove WebSocket client for the viewer's tests, and a protobuf decoder of SceneUpdate; no tests here.

The client speaks the Foxglove WebSocket protocol with the ``websockets`` library; it offers
both subprotocol names, ``foxglove.websocket.v1`` and ``foxglove.sdk.v1`` (the name the pinned
foxglove-sdk accepts; it refuses the older one with HTTP 400), and the server picks. The
server's JSON ``advertise`` lists the channels, the client sends a JSON ``subscribe``, the
server sends binary message data (opcode 1, subscription id uint32,
log time uint64, payload; little endian). The SceneUpdate payload is protobuf: decoded here by a
dozen lines of wire format, so the tests need no protobuf library. Field numbers are those of
the foxglove schemas (SceneUpdate.entities = 2; SceneEntity: frame_id 2, id 3, arrows 7,
cubes 8, cylinders 10, lines 11; primitives: pose 1, size 2; Pose: position 1, orientation 2;
Vector3 / Quaternion: x 1, y 2, z 3, w 4).
"""

from __future__ import annotations

import contextlib
import json
import struct
import time
from typing import Any

from websockets.sync.client import connect

__all__ = ["FoxgloveClient", "decode_scene_update", "parse_protobuf"]

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
_MESSAGE_DATA = 0x01


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    result = shift = 0
    while True:
        b = buf[i]
        i += 1
        result |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return result, i


def parse_protobuf(buf: bytes) -> dict[int, list[Any]]:
    """Fields of a protobuf message: number -> values (varint int, fixed64 as double, bytes, fixed32 as float)."""
    out: dict[int, list[Any]] = {}
    i = 0
    while i < len(buf):
        key, i = _varint(buf, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(buf, i)
        elif wire == 1:
            value = struct.unpack_from("<d", buf, i)[0]
            i += 8
        elif wire == 2:
            n, i = _varint(buf, i)
            value = bytes(buf[i : i + n])
            i += n
        elif wire == 5:
            value = struct.unpack_from("<f", buf, i)[0]
            i += 4
        else:
            raise ValueError(f"unsupported wire type {wire}")
        out.setdefault(number, []).append(value)
    return out


def _vector(buf: bytes | None, keys: str = "xyz") -> tuple[float, ...]:
    fields = parse_protobuf(buf or b"")
    return tuple(fields.get(k + 1, [0.0])[0] for k in range(len(keys)))  # proto3 leaves out zeros


def _primitive(buf: bytes) -> dict[str, tuple[float, ...]]:
    f = parse_protobuf(buf)
    pose = parse_protobuf(f.get(1, [b""])[0])
    out = {"position": _vector(pose.get(1, [b""])[0]), "orientation": _vector(pose.get(2, [b""])[0], "xyzw")}
    size = f.get(2, [None])[0]
    if isinstance(size, bytes):  # cubes and cylinders (an arrow's field 2 is its shaft length)
        out["size"] = _vector(size)
    return out


def decode_scene_update(payload: bytes) -> dict[str, dict[str, Any]]:
    """Entities of a protobuf SceneUpdate by id: frame_id, cubes, cylinders, arrows (poses, sizes), line count."""
    entities = {}
    for raw in parse_protobuf(payload).get(2, []):
        e = parse_protobuf(raw)
        entities[e.get(3, [b""])[0].decode()] = {
            "frame_id": e.get(2, [b""])[0].decode(),
            "cubes": [_primitive(c) for c in e.get(8, [])],
            "cylinders": [_primitive(c) for c in e.get(10, [])],
            "arrows": [_primitive(c) for c in e.get(7, [])],
            "lines": len(e.get(11, [])),
        }
    return entities


class FoxgloveClient:
    """A connection to a Foxglove WebSocket server; a context manager."""

    def __init__(self, url: str, timeout: float = 10.0) -> None:
        self._stack = contextlib.ExitStack()
        self.ws = self._stack.enter_context(
            connect(url, subprotocols=list(SUBPROTOCOLS), open_timeout=timeout, max_size=None)  # type: ignore[arg-type]
        )
        self.channels: dict[str, dict[str, Any]] = {}  # topic -> the advertised channel
        self._subs: dict[int, str] = {}

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()

    def _take_json(self, text: str) -> None:
        msg = json.loads(text)
        if msg.get("op") == "advertise":
            for ch in msg["channels"]:
                self.channels[ch["topic"]] = ch

    def wait_for_channel(self, topic: str, timeout: float = 10.0) -> dict[str, Any]:
        """Return the advertised channel of ``topic``, reading the server's messages until it is advertised."""
        deadline = time.monotonic() + timeout
        while topic not in self.channels:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"{topic} not advertised in {timeout} s (have {sorted(self.channels)})")
            try:
                msg = self.ws.recv(timeout=remaining)
            except TimeoutError:
                continue
            if isinstance(msg, str):
                self._take_json(msg)
        return self.channels[topic]

    def subscribe(self, topic: str, sub_id: int = 1) -> None:
        """Subscribe to an advertised channel."""
        channel = self.wait_for_channel(topic)
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": sub_id, "channelId": channel["id"]}]}))
        self._subs[sub_id] = topic

    def next_message(self, topic: str, timeout: float = 10.0) -> tuple[int, bytes]:
        """(log time [ns], payload) of the next message of a subscribed ``topic``."""
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"no message on {topic} in {timeout} s")
            try:
                msg = self.ws.recv(timeout=remaining)
            except TimeoutError:
                continue
            if isinstance(msg, str):
                self._take_json(msg)
                continue
            if msg[0] == _MESSAGE_DATA:
                sub_id, log_time = struct.unpack_from("<IQ", msg, 1)
                if self._subs.get(sub_id) == topic:
                    return log_time, bytes(msg[13:])
