"""A minimal PX4 ULog writer (the file format of PX4's docs/en/dev_log/ulog_file_format.md), for tests.

pyulog 1.3 can re-serialise a parsed log but has no creation API, so tests that need a ULog with known
contents write one here: header, flag bits, formats (``F``), info (``I``), parameters (``P``), subscriptions
(``A``), data (``D``, in time order across topics), parameter changes in the data section, and text lines
(``L``). All little-endian. Every format has a ``uint64_t timestamp`` first (pyulog finds it by name).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["Topic", "write_ulog"]

_TYPES = {
    "int8_t": "b",
    "uint8_t": "B",
    "int16_t": "h",
    "uint16_t": "H",
    "int32_t": "i",
    "uint32_t": "I",
    "int64_t": "q",
    "uint64_t": "Q",
    "float": "f",
    "double": "d",
    "bool": "?",
    "char": "c",
}


@dataclass
class Topic:
    """One topic instance: ``fields`` [(type, name, count)] after the timestamp; ``rows`` [(t_us, [values...])]."""

    name: str
    fields: list
    rows: list = field(default_factory=list)
    multi_id: int = 0

    def fmt(self) -> str:
        parts = ["uint64_t timestamp"]
        for typ, name, count in self.fields:
            parts.append(f"{typ}[{count}] {name}" if count > 1 else f"{typ} {name}")
        return f"{self.name}:" + "".join(p + ";" for p in parts)

    def pack(self, t_us: int, values) -> bytes:
        """The packed row; a trailing ``_padding*`` field is declared in the format but not written (as PX4 does)."""
        out = struct.pack("<Q", int(t_us))
        vals = list(values)
        i = 0
        fields = list(self.fields)
        trailing = len(fields) and fields[-1][1].startswith("_padding")
        for j, (typ, _name, count) in enumerate(fields):
            if trailing and j == len(fields) - 1:
                i += count
                continue
            code = _TYPES[typ]
            for _ in range(count):
                v = vals[i]
                i += 1
                if code == "c":
                    out += bytes([int(v)])
                elif code in "fd":
                    out += struct.pack("<" + code, float(v))
                elif code == "?":
                    out += struct.pack("<?", bool(v))
                else:
                    out += struct.pack("<" + code, int(v))
        if i != len(vals):
            raise ValueError(f"{self.name}: {len(vals)} values for {i} fields")
        return out


def _msg(kind: str, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def _kv(typ: str, key: str, raw: bytes) -> bytes:
    k = f"{typ} {key}".encode()
    return struct.pack("<B", len(k)) + k + raw


def write_ulog(
    path: Path,
    topics: list,
    *,
    start_us: int,
    info: dict | None = None,
    params: dict | None = None,
    param_changes: list | None = None,
    text: list | None = None,
) -> Path:
    """Write ``topics`` (a list of :class:`Topic`) to ``path``.

    info : name -> str (written as ``char[n]``) or int (``uint32_t``); params : name -> int (``int32_t``) or
    float (``float``); param_changes : [(t_us, name, value)]; text : [(t_us, level 0..7, message)].
    """
    out = bytearray(b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", int(start_us)))
    out += _msg("B", bytes(16) + bytes(24))
    formats = {}
    for tp in topics:  # one format per topic name
        formats.setdefault(tp.name, tp)
    for tp in formats.values():
        out += _msg("F", tp.fmt().encode())
    for key, value in (info or {}).items():
        if isinstance(value, str):
            out += _msg("I", _kv(f"char[{len(value)}]", key, value.encode()))
        else:
            out += _msg("I", _kv("uint32_t", key, struct.pack("<I", int(value))))

    def param(name, value) -> bytes:
        if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
            return _msg("P", _kv("int32_t", name, struct.pack("<i", int(value))))
        return _msg("P", _kv("float", name, struct.pack("<f", float(value))))

    for name, value in (params or {}).items():
        out += param(name, value)
    events = []  # (t_us, order, bytes)
    for msg_id, tp in enumerate(topics):
        out += _msg("A", struct.pack("<BH", tp.multi_id, msg_id) + tp.name.encode())
        for t_us, values in tp.rows:
            events.append((int(t_us), 1, _msg("D", struct.pack("<H", msg_id) + tp.pack(t_us, values))))
    for t_us, name, value in param_changes or []:
        events.append((int(t_us), 0, param(name, value)))
    for t_us, level, message in text or []:
        events.append((int(t_us), 2, _msg("L", struct.pack("<BQ", 48 + int(level), int(t_us)) + message.encode())))
    events.sort(key=lambda e: (e[0], e[1]))
    for _, _, data in events:
        out += data
    Path(path).write_bytes(bytes(out))
    return Path(path)
