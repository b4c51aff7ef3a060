"""Mutations of the fuzz seeds (``fuzz_readers.py``): bytes, header numbers, JSON values, zip bombs, file types.

Each mutation takes its randomness from the generator it is given, so input ``i`` of a reader is the
same in every run and in every chunk of a long run.
"""

from __future__ import annotations

import json
import os
import re
import struct
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

import fuzz_outputs as fo

__all__ = ["mutate"]

# -- mutations -------------------------------------------------------------------------------------
_HOSTILE_NUMBERS = [
    b"0",
    b"-1",
    b"1000000000",
    b"9223372036854775808",
    b"1e400",
    b"nan",
    b"inf",
    b"-inf",
    b"abc",
    b"4294967295",
    b"1e-45",
    b"3.5",
]
_HOSTILE_JSON: list[Any] = ["abc", 5, -1, 10**9, 10**19, 1e300, None, [], {}, True, [5], [1, 2], "nan"]
_NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def _files(target: Path) -> list[Path]:
    if target.is_dir():
        return sorted(p for p in target.rglob("*") if p.is_file() and not p.is_symlink())
    siblings = [p for p in target.parent.iterdir() if p.is_file() and not p.name.startswith(".")]
    return sorted(siblings)


def _bytes_mutation(data: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    b = bytearray(data)
    kind = str(rng.choice(["flip", "truncate", "insert", "run", "number", "field"]))
    n = len(b)
    if kind == "flip" and n:
        for _ in range(int(rng.integers(1, 9))):
            i = int(rng.integers(n))
            b[i] ^= 1 << int(rng.integers(8))
    elif kind == "truncate":
        b = b[: int(rng.integers(0, max(n, 1)))]
    elif kind == "insert":
        i = int(rng.integers(0, n + 1))
        b[i:i] = rng.integers(0, 256, int(rng.integers(1, 64))).astype(np.uint8).tobytes()
    elif kind == "run" and n:
        i = int(rng.integers(n))
        b[i : i + int(rng.integers(1, 16))] = bytes([int(rng.choice([0, 255]))]) * int(rng.integers(1, 16))
    elif kind == "number":
        # header numbers: .npy shapes, XML attributes, ENVI fields, YAML sizes
        head = int(min(n, rng.choice([256, 4096, n or 1])))
        matches = list(_NUMBER.finditer(bytes(b[:head])))
        if matches:
            m = matches[int(rng.integers(len(matches)))]
            b[m.start() : m.end()] = _HOSTILE_NUMBERS[int(rng.integers(len(_HOSTILE_NUMBERS)))]
    elif n >= 8:  # a binary length/size field: 4 or 8 bytes at an aligned offset made huge
        width = int(rng.choice([4, 8]))
        i = int(rng.integers(0, (n - width) // width + 1)) * width
        value = int(rng.choice([2**31 - 1, 2**32 - 1, 2**40, 2**63 - 1, 2**64 - 1]))
        b[i : i + width] = (value % (1 << (8 * width))).to_bytes(width, "little")
    return kind, bytes(b)


def _json_mutation(obj: Any, rng: np.random.Generator) -> tuple[Any, str]:
    """Replace one value (at any depth) of a JSON document with a hostile one; say which."""
    slots: list[tuple[Any, Any, str]] = []

    def walk(node: Any, where: str) -> None:
        items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else []
        for key, value in items:
            slots.append((node, key, f"{where}/{key}"))
            walk(value, f"{where}/{key}")

    walk(obj, "")
    if not slots:
        return obj, "nothing to edit"
    node, key, where = slots[int(rng.integers(len(slots)))]
    node[key] = _HOSTILE_JSON[int(rng.integers(len(_HOSTILE_JSON)))]
    return obj, f"{where} = {json.dumps(node[key])}"


def _npz_bomb(path: Path, rng: np.random.Generator) -> str:
    """An .npz whose cube entry declares gigabytes: zip directory and .npy header both edited."""
    shape = (int(rng.choice([40_000, 200_000])), 20_000, 3)
    header = {"descr": "<f4", "fortran_order": False, "shape": shape}
    text = repr(header).encode() + b" " * 16
    head = b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text) + 1) + text + b"\n"
    with zipfile.ZipFile(path) as z:
        data = {n: z.read(n) for n in z.namelist() if n != "cube.npy"}
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for n, v in data.items():
            z.writestr(n, v)
        z.writestr("cube.npy", head + bytes(1 << 16))
    raw = bytearray(path.read_bytes())
    declared = len(head) + 4 * int(np.prod(shape))
    # central-directory and local-header uncompressed sizes of cube.npy → the declared size (zip64 avoided)
    for sig, off in ((b"PK\x01\x02", 24), (b"PK\x03\x04", 22)):
        i = raw.find(sig)
        while i >= 0:
            name_at = i + (46 if sig == b"PK\x01\x02" else 30)
            nlen = struct.unpack_from("<H", raw, i + (28 if sig == b"PK\x01\x02" else 26))[0]
            if raw[name_at : name_at + nlen] == b"cube.npy":
                struct.pack_into("<I", raw, i + off, min(declared, 2**32 - 1))
            i = raw.find(sig, i + 4)
    path.write_bytes(bytes(raw))
    return f"zip bomb: cube.npy declares {declared} bytes"


def mutate(target: Path, reader: str, rng: np.random.Generator) -> str:
    """Mutate the seed at ``target`` in place; return a description of what was done."""
    files = _files(target)
    victim = files[int(rng.integers(len(files)))]
    roll = float(rng.random())
    if reader == "manifest":
        if roll < 0.35:
            return fo.mutate_manifest(target / "manifest.json", rng)
        if roll < 0.75:
            victim, roll = target / "manifest.json", float(rng.random())
    rel = victim.relative_to(target if target.is_dir() else target.parent)
    if reader == "npz" and roll < 0.1:
        return _npz_bomb(victim if victim.suffix == ".npz" else target, rng)
    if roll < 0.12:
        kind = str(rng.choice(["fifo", "devzero", "dangling", "loop", "folder"]))
        victim.unlink()
        if kind == "fifo":
            os.mkfifo(victim)
        elif kind == "devzero":
            victim.symlink_to("/dev/zero")
        elif kind == "dangling":
            victim.symlink_to(victim.with_name("missing-target"))
        elif kind == "loop":
            victim.symlink_to(victim.name)
        else:
            victim.mkdir()
        return f"{rel}: replaced by a {kind}"
    if victim.name.endswith(".json") and roll < 0.55:
        try:
            doc = json.loads(victim.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError):
            doc = None
        if doc is not None:
            doc, where = _json_mutation(doc, rng)
            victim.write_text(json.dumps(doc), encoding="utf-8")
            return f"{rel}: JSON value edited: {where}"
    kind, data = _bytes_mutation(victim.read_bytes(), rng)
    victim.write_bytes(data)
    return f"{rel}: {kind}"
