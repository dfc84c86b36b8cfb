#!/usr/bin/env python3
"""Add (or refresh) the `content_hash` metadata of cuniform model files in place.

Usage: tools/rehash-model.py MODEL.safetensors...

The tensors' bytes and every other metadata entry are kept exactly; only the safetensors
header gains the `content_hash` key, computed as `cuniform::neural::model::content_hash` does:
FNV-1a 64 over the length-prefixed `system` and `meta` strings, then per tensor (in name order)
its name, its shape as u64 little-endian values and its raw little-endian f32 bytes.
"""
import json
import struct
import sys


def fnv1a(data: bytes) -> int:
    h = 0xCBF29CE484222325
    for b in data:
        h ^= b
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def part(b: bytes) -> bytes:
    return struct.pack("<Q", len(b)) + b


def rehash(path: str) -> None:
    raw = open(path, "rb").read()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    data = raw[8 + n :]
    md = header["__metadata__"]
    buf = part(md["system"].encode()) + part(md["meta"].encode())
    for name in sorted(k for k in header if k != "__metadata__"):
        t = header[name]
        if t["dtype"] != "F32":
            raise SystemExit(f"{path}: tensor {name} is not F32")
        lo, hi = t["data_offsets"]
        buf += part(name.encode())
        buf += part(b"".join(struct.pack("<Q", d) for d in t["shape"]))
        buf += part(data[lo:hi])
    md["content_hash"] = f"{fnv1a(buf):016x}"
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)) + text + data)
    print(f"{path}: content_hash {md['content_hash']}")


if __name__ == "__main__":
    for p in sys.argv[1:]:
        rehash(p)
