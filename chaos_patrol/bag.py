"""A rosbag2 record (MCAP storage) of a run, for Foxglove, PlotJuggler and ``ros2 bag``.

Written with ``rosbags`` (PyPI, pure Python): the messages' CDR bytes as rclpy received them,
one connection per topic with the message definitions of ROS 2 Jazzy, so any rosbag2 reader
opens the bag. ``rosbags`` is optional: on a robot laptop without it the demo says how to get
it and writes its CSV report alone.
"""

from __future__ import annotations

from pathlib import Path

#: Why no bag is written, when ``rosbags`` is missing.
MISSING = ('no rosbag2 record: the optional package "rosbags" is not installed '
           '(pip install rosbags) - the CSV report is written all the same')


def available() -> bool:
    """True if ``rosbags`` can be imported."""
    try:
        import rosbags.rosbag2  # noqa: F401
    except ImportError:
        return False
    return True


class BagWriter:
    """Write serialized ROS 2 messages to a rosbag2 folder with MCAP storage.

    Parameters
    ----------
    path
        The bag folder to create (it must not exist; rosbag2 bags are folders holding
        ``metadata.yaml`` and the ``.mcap`` file).
    """

    def __init__(self, path: str | Path):
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        self.path = Path(path)
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self._writer = Writer(self.path, version=8, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}

    def write(self, topic: str, msgtype: str, stamp_ns: int, data: bytes) -> None:
        """Append one message (``msgtype`` like ``nav_msgs/msg/Odometry``, CDR ``data``)."""
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=self.typestore)
            self._connections[topic] = conn
            self.counts[topic] = 0
        self._writer.write(conn, int(stamp_ns), bytes(data))
        self.counts[topic] += 1

    def close(self) -> None:
        """Finish the bag (writes the index and metadata.yaml)."""
        self._writer.close()


def read_counts(path: str | Path) -> dict[str, int]:
    """Messages per topic of a rosbag2 folder (read back with ``rosbags``)."""
    from rosbags.rosbag2 import Reader

    with Reader(Path(path)) as reader:
        return {c.topic: c.msgcount for c in reader.connections}
