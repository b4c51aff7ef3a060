"""Walk a ROS 1 bag or an MCAP file's record lengths before :mod:`rosbags` reads it.

rosbags trusts every length and offset it reads: a damaged length field makes it ask for up to
4 GiB (ROS 1) or 2⁶⁴ bytes (MCAP) at once, and a chunk's declared uncompressed size is allocated
before it is inflated. :func:`check_bag_file` walks the top-level records (one seek each, nothing
large is read), checks that every record lies inside the file, that every offset the readers
follow (index position, chunk positions, summary offsets) is the start of a record, and that no
chunk declares more than :data:`MAX_INFLATION` × its stored size (+ 1 MiB) uncompressed. The
largest single allocation rosbags then makes is bounded by that chunk size.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import BinaryIO

from hyperdrive.io.errors import BagError

__all__ = ["MAX_INFLATION", "check_bag_file"]

#: largest uncompressed / stored size of one chunk accepted [ratio]
MAX_INFLATION = 1024
_SLACK = 1 << 20
_ROS1_MAGIC = b"#ROSBAG V2.0\n"
_MCAP_MAGIC = b"\x89MCAP0\r\n"


def _fail(path: Path, offset: int, problem: str) -> BagError:
    return BagError(f"{path}: cannot open bag (record at byte {offset}: {problem}); the bag is truncated or corrupt")


def _inflation_ok(uncompressed: int, stored: int) -> bool:
    return uncompressed <= MAX_INFLATION * stored + _SLACK


def _ros1_fields(header: bytes, path: Path, offset: int) -> dict[str, bytes]:
    fields: dict[str, bytes] = {}
    pos = 0
    while pos < len(header):
        if pos + 4 > len(header):
            raise _fail(path, offset, "header field length runs past the header")
        (n,) = struct.unpack_from("<I", header, pos)
        pos += 4
        if pos + n > len(header):
            raise _fail(path, offset, f"header field of {n} bytes runs past the header")
        name, sep, value = header[pos : pos + n].partition(b"=")
        if not sep:
            raise _fail(path, offset, "header field without '='")
        fields[name.decode("latin-1")] = value
        pos += n
    return fields


def _uint(fields: dict[str, bytes], name: str, size: int, path: Path, offset: int) -> int:
    raw = fields.get(name)
    if raw is None or len(raw) != size:
        raise _fail(path, offset, f"header field {name!r} is missing or not {size} bytes")
    return int.from_bytes(raw, "little")


def _check_ros1(fh: BinaryIO, path: Path, size: int) -> None:
    starts: set[int] = set()
    targets: list[tuple[int, int]] = []  # (offset followed, record it was read from)
    pos = len(_ROS1_MAGIC)
    while pos < size:
        starts.add(pos)
        fh.seek(pos)
        head = fh.read(4)
        if len(head) < 4:
            raise _fail(path, pos, "header length cut off")
        (hlen,) = struct.unpack("<I", head)
        if pos + 8 + hlen > size:
            raise _fail(path, pos, f"header of {hlen} bytes runs past the end of the {size}-byte file")
        fields = _ros1_fields(fh.read(hlen), path, pos)
        (dlen,) = struct.unpack("<I", fh.read(4))
        if pos + 8 + hlen + dlen > size:
            raise _fail(path, pos, f"data of {dlen} bytes runs past the end of the {size}-byte file")
        op = fields.get("op", b"")
        if op == b"\x03":  # bag header: where the index starts
            index_pos = _uint(fields, "index_pos", 8, path, pos)
            if index_pos:
                targets.append((index_pos, pos))
        elif op == b"\x05":  # chunk: declared uncompressed size
            declared = _uint(fields, "size", 4, path, pos)
            if not _inflation_ok(declared, dlen):
                raise _fail(path, pos, f"chunk declares {declared} bytes uncompressed from {dlen} stored")
        elif op == b"\x06":  # chunk info: where its chunk is
            targets.append((_uint(fields, "chunk_pos", 8, path, pos), pos))
        pos += 8 + hlen + dlen
    for target, where in targets:
        if target not in starts:
            raise _fail(path, where, f"points to byte {target}, which is not the start of a record")


def _mcap_str(data: bytes, pos: int) -> int:
    (n,) = struct.unpack_from("<I", data, pos)
    return pos + 4 + n


def _check_mcap(fh: BinaryIO, path: Path, size: int) -> None:
    starts: set[int] = set()
    targets: list[tuple[int, int]] = []
    pos = len(_MCAP_MAGIC)
    end = size - len(_MCAP_MAGIC)
    while pos < end:
        starts.add(pos)
        fh.seek(pos)
        head = fh.read(9)
        if len(head) < 9:
            raise _fail(path, pos, "record header cut off")
        op, length = struct.unpack("<BQ", head)
        if pos + 9 + length > end:
            raise _fail(path, pos, f"record of {length} bytes runs past the end of the {size}-byte file")
        try:
            if op == 0x06:  # chunk: start, end, uncompressed size, crc, compression, records
                fixed = fh.read(min(length, 64 + 4096))
                (uncompressed,) = struct.unpack_from("<Q", fixed, 16)
                rec = _mcap_str(fixed, 28)
                if rec > len(fixed) - 8:
                    raise _fail(path, pos, "chunk compression name runs past the record")
                (stored,) = struct.unpack_from("<Q", fixed, rec)
                if stored > length or not _inflation_ok(uncompressed, stored):
                    raise _fail(path, pos, f"chunk declares {uncompressed} bytes uncompressed from {stored} stored")
            elif op == 0x08:  # chunk index: where the chunk is and how big it says it is
                body = fh.read(length)
                chunk_start, chunk_length = struct.unpack_from("<QQ", body, 16)
                p = 32 + 4 + struct.unpack_from("<I", body, 32)[0] + 8
                p = _mcap_str(body, p)
                compressed, uncompressed = struct.unpack_from("<QQ", body, p)
                if compressed > chunk_length or not _inflation_ok(uncompressed, compressed):
                    raise _fail(path, pos, f"chunk index declares {uncompressed} bytes from {compressed} stored")
                targets.append((chunk_start, pos))
            elif op == 0x0E:  # summary offset: group start
                body = fh.read(length)
                targets.append((struct.unpack_from("<Q", body, 1)[0], pos))
            elif op == 0x02:  # footer: summary start, summary offset start
                body = fh.read(length)
                for offset in struct.unpack_from("<QQ", body, 0):
                    if offset:
                        targets.append((offset, pos))
        except struct.error:
            raise _fail(path, pos, f"record of type 0x{op:02x} is shorter than its fields") from None
        pos += 9 + length
    for target, where in targets:
        if target not in starts:
            raise _fail(path, where, f"points to byte {target}, which is not the start of a record")


def check_bag_file(path: Path, size: int) -> None:
    """Raise :class:`BagError` unless the ROS 1 bag or MCAP file at ``path`` has sane record lengths.

    Files of other kinds (sqlite3 databases, YAML, foreign files) are left to their own readers.
    """
    try:
        with open(path, "rb") as fh:
            magic = fh.read(len(_ROS1_MAGIC))
            if magic.startswith(_MCAP_MAGIC):
                _check_mcap(fh, path, size)
            elif magic == _ROS1_MAGIC:
                _check_ros1(fh, path, size)
    except OSError as exc:
        raise BagError(f"{path}: cannot read ({exc.strerror})") from None
