"""rosbags' MCAP writer with the MCAP checksums filled in (rosbags writes 0, MCAP's "not computed").

:class:`CrcMcapWriter` writes the same records, byte for byte, as :class:`rosbags.rosbag2.storage_mcap.McapWriter`,
except three CRC-32 fields (zlib's, as the MCAP specification wants):

- each Chunk's ``uncompressed_crc``: of the chunk's records before compression;
- DataEnd's ``data_section_crc``: of every byte of the file before the DataEnd record (magic included);
- Footer's ``summary_crc``: of the summary section through the Footer's ``summary_offset_start`` field.

The parent writes a chunk or the end of the file into a capture (:class:`_Capture`) that keeps the file's offsets;
the CRC fields are set in the captured bytes, which then go to the file. The data-section CRC runs over what has
been written (:attr:`CrcMcapWriter.data_crc`); :class:`~wmm_control.bag.writer.BagWriter` keeps it with the rest
of its state when it cuts a file back after a write error.
"""

from __future__ import annotations

from zlib import crc32

from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import StoragePlugin
from rosbags.rosbag2.storage_mcap import McapWriter

__all__ = ["CrcMcapWriter", "CrcWriter", "CHUNK_CRC_AT", "FOOTER_BYTES"]

CHUNK_CRC_AT = 1 + 8 + 24  # a Chunk record: opcode, length, start time, end time, uncompressed size, then the CRC
FOOTER_BYTES = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, summary_crc
_MAGIC_BYTES = 8
_DATA_END_OP = 0x0F


class _Capture:
    """A write-only file that keeps what is written in memory, its offsets those of the real file from ``base``."""

    def __init__(self, base: int) -> None:
        self.base = base
        self.data = bytearray()

    def tell(self) -> int:
        return self.base + len(self.data)

    def write(self, b) -> int:
        self.data += b
        return len(b)

    def close(self) -> None:
        """(The parent closes its file at the end: the real one is closed by the caller.)"""


class CrcMcapWriter(McapWriter):
    """rosbags' MCAP storage writer, with the chunk, data-section and summary CRCs (module docstring)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.bio.flush()
        with open(self.path, "rb") as f:  # the magic and the header the parent wrote
            self.data_crc = crc32(f.read())

    def _captured(self, write) -> bytearray:
        """What ``write()`` writes to the file, written to a capture instead (the file's offsets kept)."""
        real, cap = self.bio, _Capture(self.bio.tell())
        self.bio = cap
        try:
            write()
        finally:
            self.bio = real
        return cap.data

    def close_chunk(self) -> None:
        """The parent's chunk and message indexes, with the chunk's CRC, to the file."""
        crc = crc32(self.chunk.bio.getbuffer())
        out = self._captured(super().close_chunk)
        out[CHUNK_CRC_AT:CHUNK_CRC_AT + 4] = crc.to_bytes(4, "little")
        self.data_crc = crc32(out, self.data_crc)
        self.bio.write(out)

    def close(self, version: int, metadata: str) -> None:
        """The parent's metadata record, DataEnd, summary and footer, with the data and summary CRCs."""
        if self.chunk.bio.tell():
            self.close_chunk()
        start = self.bio.tell()
        out = self._captured(lambda: super(CrcMcapWriter, self).close(version, metadata))
        end_at = 9 + int.from_bytes(out[1:9], "little")  # after the metadata record: DataEnd
        if out[end_at] != _DATA_END_OP:
            raise RuntimeError(f"rosbags' MCAP layout changed: no DataEnd at byte {start + end_at}")
        data_crc = crc32(out[:end_at], self.data_crc)
        out[end_at + 9:end_at + 13] = data_crc.to_bytes(4, "little")
        footer = len(out) - _MAGIC_BYTES - FOOTER_BYTES
        summary_start = int.from_bytes(out[footer + 9:footer + 17], "little") - start
        summary_crc = crc32(out[summary_start:footer + FOOTER_BYTES - 4])
        out[footer + FOOTER_BYTES - 4:footer + FOOTER_BYTES] = summary_crc.to_bytes(4, "little")
        self.bio.write(out)
        self.bio.close()


class CrcWriter(Writer):
    """rosbags' rosbag2 writer whose MCAP storage is :class:`CrcMcapWriter` (the rest as rosbags writes it)."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: CrcMcapWriter}
