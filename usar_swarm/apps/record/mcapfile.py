"""The recording file: every message of one world in MCAP, as it crossed Zenoh.

One MCAP channel per Zenoh key (the channel's topic is the key), message encoding
``msgpack`` (the payload bytes exactly as published, see docs/protocol.md), and one schema
per message type: name ``usar_swarm/<type>``, encoding ``jsonschema``, listing the type's
fields as the codec knows them. A message's ``log_time`` is the **sim** time (ns) of the
latest ``clock`` the recorder had seen when it arrived, its ``publish_time`` the wall time (ns
since the epoch) of its arrival, ``sequence`` its arrival index on its channel. Sim time
restarts at 0 after a reset, so the file's order, not ``log_time``, is arrival order.

Metadata ``usar_swarm``: ``world``, ``schema_version``, ``config`` (the world's effective
config YAML, when it answered), ``started_wall_ns``. Metadata ``usar_swarm.stats`` (written
at the end): messages received and written, per type.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import msgpack
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from usar_swarm.base import codec

ENCODING = "msgpack"
SCHEMA_PREFIX = "usar_swarm/"
UNKNOWN = ""  # a payload whose type tag cannot be read: recorded without a schema
META = "usar_swarm"
STATS = "usar_swarm.stats"
PROFILE = "usar_swarm"
_JSON_TYPES = {
    "float": {"type": "number"},
    "int": {"type": "integer"},
    "str": {"type": "string"},
    "bool": {"type": "boolean"},
    "bytes": {"type": "string", "contentEncoding": "binary"},
    "list": {"type": "array"},
    "dict": {"type": "object"},
    "np.ndarray": {
        "type": "object",
        "description": "numpy array as {nd: [dtype, shape, raw C-order bytes]}",
    },
}


def type_of(payload: bytes) -> str:
    """The ``_t`` tag of a codec payload (``_t`` is its first key), or :data:`UNKNOWN`."""
    try:
        unpacker = msgpack.Unpacker(raw=False)
        unpacker.feed(payload[:128])
        if unpacker.read_map_header() < 2 or unpacker.unpack() != "_t":
            return UNKNOWN
        tag = unpacker.unpack()
    except Exception:  # garbage of any kind: recorded as it came, without a schema
        return UNKNOWN
    return tag if isinstance(tag, str) and tag in codec._REGISTRY else UNKNOWN


def json_schema(type_name: str) -> dict[str, Any]:
    """A JSON schema of message type ``type_name``: its fields and their basic types."""
    cls = codec._REGISTRY[type_name]
    props: dict[str, Any] = {
        "_t": {"const": type_name},
        "_v": {"const": codec.SCHEMA_VERSION},
    }
    required = ["_t", "_v"]
    for f in dataclasses.fields(cls):
        ann = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
        base = ann.split("[", 1)[0].split(" | ")[0]
        prop: dict[str, Any] = dict(_JSON_TYPES.get(base, {}))
        if "None" in ann:
            props[f.name] = {"anyOf": [prop, {"type": "null"}]} if prop else {}
        else:
            props[f.name] = prop
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            required.append(f.name)
    return {
        "title": f"{SCHEMA_PREFIX}{type_name}",
        "description": f"usar-swarm message {type_name!r}, schema version "
        f"{codec.SCHEMA_VERSION} (docs/protocol.md), encoded as msgpack",
        "type": "object",
        "properties": props,
        "required": required,
    }


class RecordWriter:
    """Writes arriving messages to an MCAP stream (not thread-safe: one writer thread)."""

    def __init__(self, out: IO[bytes], *, meta: dict[str, str]) -> None:
        self._writer = Writer(out, chunk_size=4 * 2**20, compression=CompressionType.LZ4)
        self._writer.start(profile=PROFILE, library="usar-swarm")
        self._writer.add_metadata(META, meta)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self.written: dict[str, int] = {}

    def _schema(self, type_name: str) -> int:
        if type_name == UNKNOWN:
            return 0
        sid = self._schemas.get(type_name)
        if sid is None:
            data = json.dumps(json_schema(type_name)).encode()
            sid = self._writer.register_schema(f"{SCHEMA_PREFIX}{type_name}", "jsonschema", data)
            self._schemas[type_name] = sid
        return sid

    def write(self, key: str, payload: bytes, *, sim_ns: int, wall_ns: int) -> None:
        type_name = type_of(payload)
        channel = self._channels.get(key)
        if channel is None:
            channel = self._writer.register_channel(
                topic=key, message_encoding=ENCODING, schema_id=self._schema(type_name)
            )
            self._channels[key] = channel
        seq = self._sequence.get(key, 0)
        self._sequence[key] = seq + 1
        self._writer.add_message(
            channel_id=channel, log_time=sim_ns, publish_time=wall_ns, sequence=seq, data=payload
        )
        label = type_name or "unknown"
        self.written[label] = self.written.get(label, 0) + 1

    def finish(self, stats: dict[str, str]) -> None:
        self._writer.add_metadata(STATS, stats)
        self._writer.finish()


@dataclass(frozen=True)
class Record:
    """One recorded message."""

    key: str
    type: str  # the schema's message type, UNKNOWN without one
    sim_ns: int
    wall_ns: int
    data: bytes


def read_records(path: Path) -> Iterator[Record]:
    """Every message of a recording in arrival order."""
    with Path(path).open("rb") as fh:
        reader = make_reader(fh)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            name = schema.name if schema is not None else ""
            yield Record(
                key=channel.topic,
                type=name.removeprefix(SCHEMA_PREFIX),
                sim_ns=message.log_time,
                wall_ns=message.publish_time,
                data=bytes(message.data),
            )


def read_metadata(path: Path) -> dict[str, dict[str, str]]:
    """The recording's metadata records by name (``usar_swarm``, ``usar_swarm.stats``)."""
    with Path(path).open("rb") as fh:
        return {m.name: dict(m.metadata) for m in make_reader(fh).iter_metadata()}
