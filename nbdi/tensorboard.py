"""A minimal TensorBoard scalar writer (no TensorFlow / tensorboard package needed to write).

Writes ``events.out.tfevents.*`` files: TFRecord framing (length, masked CRC-32C, payload, masked
CRC-32C) of ``Event`` protocol buffers holding one ``Summary.Value(tag, simple_value)`` each. The
few protobuf fields needed are encoded by hand. ``tensorboard --logdir RUN/tb`` reads them.
"""

from __future__ import annotations

import os
import socket
import struct
import time
from pathlib import Path


def _crc32c_table() -> list[int]:
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0x82F63B78 if c & 1 else c >> 1
        table.append(c)
    return table


_TABLE = _crc32c_table()


def crc32c(data: bytes) -> int:
    c = 0xFFFFFFFF
    for b in data:
        c = _TABLE[(c ^ b) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


def _masked_crc(data: bytes) -> int:
    c = crc32c(data)
    return (((c >> 15) | (c << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _field(num: int, wire: int, payload: bytes) -> bytes:
    return _varint((num << 3) | wire) + payload


def _len_field(num: int, payload: bytes) -> bytes:
    return _field(num, 2, _varint(len(payload)) + payload)


def _event(wall_time: float, step: int, *, summary: bytes | None = None, file_version: str | None = None) -> bytes:
    msg = _field(1, 1, struct.pack("<d", wall_time)) + _field(2, 0, _varint(step & (2**64 - 1)))
    if file_version is not None:
        msg += _len_field(3, file_version.encode())
    if summary is not None:
        msg += _len_field(5, summary)
    return msg


def _scalar_summary(tag: str, value: float) -> bytes:
    val = _len_field(1, tag.encode()) + _field(2, 5, struct.pack("<f", float(value)))
    return _len_field(1, val)


class ScalarWriter:
    """``add_scalars(step, {tag: value})``; appends to one event file per writer."""

    def __init__(self, logdir: str | os.PathLike):
        self.dir = Path(logdir)
        self.dir.mkdir(parents=True, exist_ok=True)
        name = f"events.out.tfevents.{int(time.time())}.{socket.gethostname()}.{os.getpid()}"
        self._f = open(self.dir / name, "ab")
        self._write(_event(time.time(), 0, file_version="brain.Event:2"))

    def _write(self, record: bytes) -> None:
        header = struct.pack("<Q", len(record))
        self._f.write(header + struct.pack("<I", _masked_crc(header)) + record
                      + struct.pack("<I", _masked_crc(record)))

    def add_scalars(self, step: int, values: dict[str, float]) -> None:
        now = time.time()
        for tag, v in values.items():
            try:
                v = float(v)
            except (TypeError, ValueError):
                continue
            if v != v:  # NaN: nothing to draw
                continue
            self._write(_event(now, int(step), summary=_scalar_summary(tag, v)))
        self._f.flush()

    def close(self) -> None:
        self._f.close()


def read_scalars(path: str | os.PathLike) -> list[tuple[int, str, float]]:
    """Parse an event file written by :class:`ScalarWriter` (for tests and quick looks)."""
    data = Path(path).read_bytes()
    out, pos = [], 0
    while pos < len(data):
        (n,) = struct.unpack_from("<Q", data, pos)
        if struct.unpack_from("<I", data, pos + 8)[0] != _masked_crc(data[pos:pos + 8]):
            raise ValueError(f"{path}: bad record-length checksum at byte {pos}")
        rec = data[pos + 12:pos + 12 + n]
        if struct.unpack_from("<I", data, pos + 12 + n)[0] != _masked_crc(rec):
            raise ValueError(f"{path}: bad record checksum at byte {pos}")
        pos += 16 + n
        step, tag, value = _parse_event(rec)
        if tag is not None:
            out.append((step, tag, value))
    return out


def _read_varint(b: bytes, i: int) -> tuple[int, int]:
    shift = n = 0
    while True:
        x = b[i]
        i += 1
        n |= (x & 0x7F) << shift
        shift += 7
        if not x & 0x80:
            return n, i


def _fields(b: bytes):
    i = 0
    while i < len(b):
        key, i = _read_varint(b, i)
        num, wire = key >> 3, key & 7
        if wire == 0:
            v, i = _read_varint(b, i)
        elif wire == 1:
            v, i = b[i:i + 8], i + 8
        elif wire == 5:
            v, i = b[i:i + 4], i + 4
        elif wire == 2:
            n, i = _read_varint(b, i)
            v, i = b[i:i + n], i + n
        else:
            raise ValueError(f"unsupported protobuf wire type {wire}")
        yield num, v


def _parse_event(rec: bytes):
    step, tag, value = 0, None, None
    for num, v in _fields(rec):
        if num == 2:
            step = v
        elif num == 5:
            for n2, val in _fields(v):
                if n2 == 1:
                    for n3, x in _fields(val):
                        if n3 == 1:
                            tag = x.decode()
                        elif n3 == 2:
                            value = struct.unpack("<f", x)[0]
    return step, tag, value
