"""A rosbag2 writer (version 9, MCAP or sqlite3) that keeps the bag readable while it writes.

A bag's `metadata.yaml` and the MCAP summary and footer are normally written when it is
closed: a recorder killed with SIGKILL would leave a file no reader opens. `BagWriter` adds
`checkpoint()`, which the recorder calls every `flush_period` wall seconds:

* MCAP (written with the `mcap` package): `Writer.flush()` ends the pending chunk; the bytes
  go to disk followed by a provisional tail (DataEnd, a Footer with no summary, the closing
  magic) in one `pwrite`, and the next write overwrites the tail. The file on disk is always a
  complete MCAP file whose data end at the last written chunk; readers (rosbags, `mcap`) then
  scan the chunks. `close()` writes the real summary (indexes, statistics) over the tail.
* sqlite3 (the standard library): the database runs in WAL mode while recording and every
  checkpoint commits and copies the pages into the main file; uncommitted data never reach
  it, so a reader that ignores journals (rosbags opens bags `immutable`) sees exactly the last
  checkpoint. On close the file returns to the rollback-journal mode.

In both cases `metadata.yaml` is rewritten (atomically) with the counts written so far. The
message definitions and type hashes come from a rosbags typestore; message data are the CDR
bytes as received. Only public APIs are used (`mcap.writer.Writer`, the typestore's
`generate_msgdef` and `hash_rihs01`); the provisional tail is MCAP's own record format.
"""
import dataclasses
import os
import sqlite3

import yaml
from mcap.writer import CompressionType, Writer as McapStreamWriter

STORAGES = ('mcap', 'sqlite3')
VERSION = 9
CHUNK_SIZE = 1 << 20
_MAGIC = b'\x89MCAP0\r\n'
# DataEnd (op 0x0F, crc 0) + Footer (op 0x02, summary_start 0, summary_offset_start 0, crc 0).
_PROVISIONAL_TAIL = (b'\x0f' + (4).to_bytes(8, 'little') + bytes(4)
                     + b'\x02' + (20).to_bytes(8, 'little') + bytes(20) + _MAGIC)
_SQLITE_SCHEMA = """
CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL,
                      metadata TEXT NOT NULL);
CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
                    serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL,
                    type_description_hash TEXT NOT NULL);
CREATE TABLE message_definitions(id INTEGER PRIMARY KEY, topic_type TEXT NOT NULL,
                                 encoding TEXT NOT NULL,
                                 encoded_message_definition TEXT NOT NULL,
                                 type_description_hash TEXT NOT NULL);
CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
                      timestamp INTEGER NOT NULL, data BLOB NOT NULL);
CREATE INDEX timestamp_idx ON messages (timestamp ASC);
INSERT INTO schema(schema_version, ros_distro) VALUES (4, 'jazzy');
"""


@dataclasses.dataclass
class Connection:
    """One topic of the bag: id, name, type, definition, hash, offered QoS (v9 dicts)."""

    id: int
    topic: str
    msgtype: str
    msgdef: str
    digest: str
    qos: list
    count: int = 0

    def qos_yaml(self):
        return yaml.safe_dump(self.qos, sort_keys=False).strip()


class _CheckpointFile:
    """The stream the MCAP writer writes to: bytes wait in memory until `commit`."""

    def __init__(self, path):
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self.base = 0
        self.pending = bytearray()

    def write(self, data):
        self.pending += data
        return len(data)

    def tell(self):
        return self.base + len(self.pending)

    def flush(self):
        pass

    def commit(self, final=False):
        """Write the pending bytes at their offset.

        The provisional tail follows them unless `final` (then the file ends with them).
        """
        blob = bytes(self.pending) if final else bytes(self.pending) + _PROVISIONAL_TAIL
        written = 0
        while written < len(blob):
            written += os.pwrite(self.fd, blob[written:], self.base + written)
        self.base += len(self.pending)
        self.pending.clear()
        if final:
            os.ftruncate(self.fd, self.base)
            os.close(self.fd)


class _McapStorage:
    suffix = '.mcap'

    def __init__(self, path):
        self.file = _CheckpointFile(path)
        self.writer = McapStreamWriter(self.file, chunk_size=CHUNK_SIZE,
                                       compression=CompressionType.NONE)
        self.writer.start(profile='ros2', library='mems_control')
        self.file.commit()
        self.schemas, self.channels, self.pending = {}, {}, False

    def add(self, conn):
        if conn.msgtype not in self.schemas:
            self.schemas[conn.msgtype] = self.writer.register_schema(
                conn.msgtype, 'ros2msg', conn.msgdef.encode())
        self.channels[conn.id] = self.writer.register_channel(
            conn.topic, 'cdr', self.schemas[conn.msgtype],
            {'offered_qos_profiles': conn.qos_yaml()})

    def write(self, conn, timestamp, data):
        """Add one message; return True when a full chunk went to disk."""
        self.writer.add_message(self.channels[conn.id], timestamp, bytes(data), timestamp)
        self.pending = True
        if self.file.pending:
            self.file.commit()
            return True
        return False

    def checkpoint(self):
        if self.pending:
            self.writer.flush()
            self.file.commit()
            self.pending = False

    def close(self, metadata):
        self.writer.add_metadata('rosbag2', {'serialized_metadata': metadata})
        self.writer.finish()
        self.file.commit(final=True)


class _Sqlite3Storage:
    suffix = '.db3'

    def __init__(self, path):
        self.path = path
        self.conn = sqlite3.connect(f'file:{path}?mode=rwc', uri=True)
        self.conn.executescript(_SQLITE_SCHEMA)
        self.conn.execute('PRAGMA journal_mode=WAL')
        self.types = set()

    def add(self, conn):
        if conn.msgtype not in self.types:
            self.types.add(conn.msgtype)
            self.conn.execute(
                'INSERT INTO message_definitions (topic_type, encoding, '
                'encoded_message_definition, type_description_hash) VALUES (?, ?, ?, ?)',
                (conn.msgtype, 'ros2msg', conn.msgdef, conn.digest))
        self.conn.execute('INSERT INTO topics VALUES (?, ?, ?, ?, ?, ?)',
                          (conn.id, conn.topic, conn.msgtype, 'cdr', conn.qos_yaml(),
                           conn.digest))

    def write(self, conn, timestamp, data):
        self.conn.execute('INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)',
                          (conn.id, timestamp, bytes(data)))
        return False

    def checkpoint(self):
        if self.conn.in_transaction:
            self.conn.commit()
            self.conn.execute('PRAGMA wal_checkpoint(TRUNCATE)')

    def close(self, metadata):
        self.conn.execute('INSERT INTO metadata (metadata_version, metadata) VALUES (?, ?)',
                          (VERSION, metadata))
        self.conn.commit()
        self.conn.execute('PRAGMA journal_mode=DELETE')
        self.conn.close()


class BagWriter:
    """A rosbag2 bag being written; its directory must not exist.

    Use: `open()`, `add_connection`, `write`, `checkpoint`, `close()`.
    """

    def __init__(self, path, storage='mcap', typestore=None):
        if storage not in STORAGES:
            raise ValueError(f'storage must be one of {list(STORAGES)}, got {storage!r}')
        self.path, self.storage_name = os.path.abspath(path), storage
        self.typestore = typestore
        self.storage = None
        self.connections = []
        self.custom_data = {}
        self.min_timestamp, self.max_timestamp = None, None

    @property
    def file_name(self):
        suffix = _McapStorage.suffix if self.storage_name == 'mcap' else _Sqlite3Storage.suffix
        return os.path.basename(self.path) + suffix

    def set_custom_data(self, key, value):
        self.custom_data[str(key)] = str(value)

    def open(self):
        """Create the bag directory (it must not exist) and its storage file."""
        os.makedirs(self.path)
        file_path = os.path.join(self.path, self.file_name)
        cls = _McapStorage if self.storage_name == 'mcap' else _Sqlite3Storage
        self.storage = cls(file_path)
        self._write_metadata()

    def add_connection(self, topic, msgtype, offered_qos_profiles=()):
        """Add a topic of `msgtype` (its definition from the typestore).

        `offered_qos_profiles` are dicts as in the rosbag2 v9 metadata.
        """
        if self.typestore is None:
            from rosbags.typesys import Stores, get_typestore
            self.typestore = get_typestore(Stores.ROS2_JAZZY)
        msgdef, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
        conn = Connection(len(self.connections) + 1, topic, msgtype, msgdef,
                          self.typestore.hash_rihs01(msgtype), list(offered_qos_profiles))
        self.storage.add(conn)
        self.connections.append(conn)
        return conn

    def write(self, conn, timestamp, data):
        """Store one serialized message received at `timestamp` (ns)."""
        if self.storage is None:
            raise ValueError(f'bag {self.path} is not open')
        chunk_written = self.storage.write(conn, timestamp, data)
        conn.count += 1
        if self.min_timestamp is None:
            self.min_timestamp = self.max_timestamp = timestamp
        self.min_timestamp = min(self.min_timestamp, timestamp)
        self.max_timestamp = max(self.max_timestamp, timestamp)
        if chunk_written:
            self._write_metadata()

    def checkpoint(self):
        """Put everything received so far on disk and refresh metadata.yaml."""
        if self.storage is None:
            return
        self.storage.checkpoint()
        self._write_metadata()

    def close(self):
        """Write the summary and the final metadata.yaml; the bag is complete."""
        storage, self.storage = self.storage, None
        if storage is not None:
            info = self._info()
            storage.close(yaml.safe_dump(info, sort_keys=False).strip())
            self._dump({'rosbag2_bagfile_information': info})

    def _info(self):
        count = sum(c.count for c in self.connections)
        start = self.min_timestamp if count else 0
        duration = self.max_timestamp - self.min_timestamp if count else 0
        return {
            'version': VERSION,
            'storage_identifier': self.storage_name,
            'relative_file_paths': [self.file_name],
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {'topic_metadata': {'name': c.topic, 'type': c.msgtype,
                                    'serialization_format': 'cdr',
                                    'offered_qos_profiles': c.qos,
                                    'type_description_hash': c.digest},
                 'message_count': c.count}
                for c in self.connections],
            'compression_format': '',
            'compression_mode': '',
            'files': [{'path': self.file_name,
                       'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration}, 'message_count': count}],
            'custom_data': dict(self.custom_data) or None,
            'ros_distro': 'jazzy',
        }

    def _write_metadata(self):
        self._dump({'rosbag2_bagfile_information': self._info()})

    def _dump(self, data):
        final = os.path.join(self.path, 'metadata.yaml')
        tmp = final + '.tmp'
        with open(tmp, 'w', encoding='utf-8') as fh:
            yaml.safe_dump(data, fh, sort_keys=False)
        os.replace(tmp, final)
