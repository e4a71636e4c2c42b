"""Read what is left of a truncated MCAP file (a recording that was killed before it finished).

An MCAP file is a header, then records (1-byte opcode, uint64 length, content), then a footer with
the closing magic; readers look for the footer first and refuse a file without it. The complete
records before the cut are still valid: `recover_mcap` copies them into a new file and closes it
with an empty footer (no summary section), which rosbags then reads by scanning, as MCAP allows.
"""

from __future__ import annotations

import struct
from pathlib import Path

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, content length
_FOOTER = 0x02
_DATA_END = 0x0F
_CLOSED_WITHOUT_SUMMARY = _RECORD_HEAD.pack(_FOOTER, 20) + struct.pack("<QQI", 0, 0, 0) + MAGIC


def mcap_files(path: Path) -> list[Path]:
    return sorted(path.glob("*.mcap")) if path.is_dir() else [path] if path.suffix == ".mcap" else []


def complete_records_end(data: bytes) -> int:
    """Byte offset just after the last complete record of a (possibly cut) MCAP file; 0 if not MCAP."""
    if not data.startswith(MAGIC):
        return 0
    position = len(MAGIC)
    while position + _RECORD_HEAD.size <= len(data):
        opcode, length = _RECORD_HEAD.unpack_from(data, position)
        end = position + _RECORD_HEAD.size + length
        if end > len(data) or opcode in (_FOOTER, _DATA_END):  # cut inside it, or the data section ended
            break
        position = end
    return position


def recover_mcap(path: Path, directory: Path) -> tuple[list[Path], int, int]:
    """Copies of the MCAP file(s) of bag `path` cut after their last complete record and closed, in
    `directory`; returns (files, bytes kept, bytes in the originals). No files when nothing is left."""
    recovered, kept, total = [], 0, 0
    directory.mkdir(parents=True, exist_ok=True)
    for source in mcap_files(path):
        data = source.read_bytes()
        end = complete_records_end(data)
        total += len(data)
        if end <= len(MAGIC):
            continue
        target = directory / source.name
        target.write_bytes(data[:end] + _CLOSED_WITHOUT_SUMMARY)
        recovered.append(target)
        kept += end
    return recovered, kept, total
