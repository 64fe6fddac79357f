"""A rosbag2 writer (rosbags library) that keeps the bag readable while it is being written.

`rosbags.rosbag2.Writer` writes `metadata.yaml` and the MCAP summary and footer only when it is
closed: a recorder killed with SIGKILL would leave a file no reader opens. `CheckpointWriter`
adds `checkpoint()`, called by the recorder every `flush_period` wall seconds:

* MCAP: the pending chunk is written out, followed by a provisional tail (DataEnd, a Footer
  with no summary, the closing magic) in the same `pwrite`; the next chunk overwrites the tail.
  So the file on disk is always a complete MCAP file whose data section ends at the last
  written chunk; readers (rosbags, the `mcap` package) then scan the chunks. `close()` writes
  the real summary (indexes, statistics) over the tail.
* sqlite3: the open transaction is committed.

and in both cases `metadata.yaml` is rewritten (atomically) with the message counts written so
far. The bag is rosbag2 metadata version 9; message data are the CDR bytes as received.
"""
import os
import sqlite3
from io import BytesIO

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
from ruamel.yaml import YAML

STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}

_MAGIC = b'\x89MCAP0\r\n'
# DataEnd (op 0x0F, crc 0) + Footer (op 0x02, summary_start 0, summary_offset_start 0, crc 0).
_PROVISIONAL_TAIL = (b'\x0f' + (4).to_bytes(8, 'little') + bytes(4)
                     + b'\x02' + (20).to_bytes(8, 'little') + bytes(20) + _MAGIC)


class _Spool:
    """Collects the writes meant for file offset `base`; `tell()` reports file offsets."""

    def __init__(self, base):
        self.base = base
        self.buf = BytesIO()

    def write(self, data):
        return self.buf.write(data)

    def tell(self):
        return self.base + self.buf.tell()

    def close(self):
        pass

    def getvalue(self):
        return self.buf.getvalue()


class CheckpointMcapWriter(McapWriter):
    """McapWriter whose file always ends with a valid footer (see the module docstring)."""

    def __init__(self, path, compression):
        super().__init__(path, compression)
        self.chunks_written = 0
        self._commit(_Spool(self.bio.tell()), tail=True)

    def close_chunk(self):
        if isinstance(self.bio, _Spool):          # inside close(): all goes to one spool
            super().close_chunk()
            return
        real, spool = self.bio, _Spool(self.bio.tell())
        self.bio = spool
        try:
            super().close_chunk()
        finally:
            self.bio = real
        self._commit(spool, tail=True)
        self.chunks_written += 1

    def has_pending_messages(self):
        return bool(self.chunk.msgs)

    def close(self, version, metadata):
        real, spool = self.bio, _Spool(self.bio.tell())
        self.bio = spool
        try:
            super().close(version, metadata)
        finally:
            self.bio = real
        self._commit(spool, tail=False)
        real.close()

    def _commit(self, spool, tail):
        """Write the spooled bytes (and the provisional tail) at their offset in one call."""
        data = spool.getvalue()
        self.bio.flush()
        fd = self.bio.fileno()
        blob = data + _PROVISIONAL_TAIL if tail else data
        written = 0
        while written < len(blob):
            written += os.pwrite(fd, blob[written:], spool.base + written)
        if not tail:
            os.ftruncate(fd, spool.base + len(blob))
        self.bio.seek(spool.base + len(data))


class CheckpointSqlite3Writer(Sqlite3Writer):
    """Sqlite3Writer that commits mid-recording.

    The database runs in WAL mode while recording and every checkpoint copies the committed
    pages into the main file: uncommitted data never reach it, so a reader that ignores
    journals (rosbags opens bags `immutable`) sees exactly the last checkpoint. On close the
    file returns to the default rollback-journal mode.
    """

    chunks_written = 0

    def __init__(self, path, compression):
        super().__init__(path, compression)
        self.conn.execute('PRAGMA journal_mode=WAL')

    def has_pending_messages(self):
        return self.conn.in_transaction

    def close_chunk(self):
        self.conn.commit()
        self.conn.execute('PRAGMA wal_checkpoint(TRUNCATE)')
        self.chunks_written += 1

    def close(self, version, metadata):
        super().close(version, metadata)
        conn = sqlite3.connect(self.path)
        try:
            conn.execute('PRAGMA journal_mode=DELETE')
        finally:
            conn.close()


class CheckpointWriter(Writer):
    """rosbags Writer (version 9) with `checkpoint()`; use as `open()` … `close()`."""

    STORAGE_PLUGINS = {StoragePlugin.MCAP: CheckpointMcapWriter,
                       StoragePlugin.SQLITE3: CheckpointSqlite3Writer}

    def __init__(self, path, storage='mcap'):
        if storage not in STORAGES:
            raise ValueError(f'storage must be one of {sorted(STORAGES)}, got {storage!r}')
        super().__init__(path, version=9, storage_plugin=STORAGES[storage])
        self._chunks_seen = 0

    def open(self):
        super().open()
        self._write_metadata()

    def write(self, connection, timestamp, data):
        super().write(connection, timestamp, data)
        if self.storage.chunks_written != self._chunks_seen:   # a full chunk went to disk
            self._chunks_seen = self.storage.chunks_written
            self._write_metadata()

    def checkpoint(self):
        """Put everything received so far on disk and refresh metadata.yaml."""
        if self.storage is None:
            return
        if self.storage.has_pending_messages():
            self.storage.close_chunk()
            self._chunks_seen = self.storage.chunks_written
        self._write_metadata()

    def _write_metadata(self):
        """metadata.yaml as `Writer.close` writes it, for the messages on disk so far."""
        count = sum(self.counts.values())
        start = self.min_timestamp if count else 0
        duration = max(0, self.max_timestamp - self.min_timestamp) if count else 0
        name = self.storage.path.name
        info = {
            'version': self.version,
            'storage_identifier': self.storage_plugin.name.lower(),
            'relative_file_paths': [name],
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {'topic_metadata': {
                    'name': c.topic, 'type': c.msgtype,
                    'serialization_format': c.ext.serialization_format,
                    'offered_qos_profiles': dump_qos_v9(c.ext.offered_qos_profiles),
                    'type_description_hash': c.digest},
                 'message_count': self.counts[c.id]}
                for c in self.connections],
            'compression_format': '',
            'compression_mode': '',
            'files': [{'path': name, 'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration}, 'message_count': count}],
            'custom_data': self.custom_data or None,
            'ros_distro': 'rosbags',
        }
        yaml = YAML(typ='safe')
        yaml.default_flow_style = False
        tmp = self.metapath.with_suffix('.yaml.tmp')
        with tmp.open('w', encoding='utf-8') as fh:
            yaml.dump({'rosbag2_bagfile_information': info}, fh)
        tmp.replace(self.metapath)
