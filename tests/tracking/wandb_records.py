"""An offline W&B run read back as W&B itself stores it: wandb 0.32 ships no reader of its own for offline runs,
so the file's framing (LevelDB's log format, as W&B documents its .wandb files) is read here, each block's CRC
checked, and every record decoded with wandb's own protobuf schema (wandb.proto.wandb_internal_pb2.Record)."""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path
from typing import Any

IDENT, HEADER = b":W&B", 7  # the file starts with ident[4], magic uint16, version uint8
BLOCK, RECORD_HEADER = 32768, 7  # checksum uint32, length uint16, type uint8
FULL, FIRST, MIDDLE, LAST = 1, 2, 3, 4


def records(path: str | Path) -> list[Any]:
    """Every record of a run-<id>.wandb file, in order, as wandb_internal_pb2.Record."""
    from wandb.proto import wandb_internal_pb2

    data = Path(path).read_bytes()
    assert data[:4] == IDENT, f"{path} is not a W&B run file"
    out, pending, offset = [], b"", HEADER
    while offset + RECORD_HEADER <= len(data):
        left = BLOCK - offset % BLOCK
        if left < RECORD_HEADER:  # a block's zero trailer
            offset += left
            continue
        checksum, length, kind = struct.unpack("<IHB", data[offset : offset + RECORD_HEADER])
        payload = data[offset + RECORD_HEADER : offset + RECORD_HEADER + length]
        assert zlib.crc32(payload, zlib.crc32(bytes([kind]))) & 0xFFFFFFFF == checksum, f"bad CRC at {offset}"
        offset += RECORD_HEADER + length
        if kind == FULL:
            out.append(payload)
        elif kind == FIRST:
            pending = payload
        elif kind == MIDDLE:
            pending += payload
        elif kind == LAST:
            out.append(pending + payload)
    return [wandb_internal_pb2.Record.FromString(payload) for payload in out]


def history(path: str | Path) -> list[dict[str, Any]]:
    """The rows a run logged (its history records), keys to values."""
    rows = []
    for record in records(path):
        if record.WhichOneof("record_type") == "history":
            items = record.history.item
            rows.append({item.key or "/".join(item.nested_key): json.loads(item.value_json) for item in items})
    return rows


def config(path: str | Path) -> dict[str, Any]:
    """The run's config, as its config records set it (each key's value, nested keys joined by dots)."""
    out: dict[str, Any] = {}
    for record in records(path):
        if record.WhichOneof("record_type") in ("config", "run"):
            items = record.config.update if record.HasField("config") else record.run.config.update
            for item in items:
                out[item.key or ".".join(item.nested_key)] = json.loads(item.value_json)
    return out
