"""
An optional Foxglove WebSocket server in the monitor (``foxglove.enabled``).

Foxglove's own ROS 2 bridge (foxglove_bridge) is a C++ package that is not on
PyPI; the ``foxglove-sdk`` package (``pip install ".[foxglove]"``) serves the
Foxglove WebSocket protocol from Python. Every output the node publishes is
mirrored to a channel of the same fully qualified topic name, as CDR with its
ROS 2 schema (``ros2msg`` text, as in the node's bags), so Foxglove decodes it
exactly like a topic from foxglove_bridge and the shipped layout
(config/layouts/foxglove_bearing.json) works unchanged: open Foxglove,
connect to ``ws://<host>:<port>``.
"""

from rclpy.serialization import serialize_message

from acbb_ros.bag.writer import message_definition
from acbb_ros.errors import ConfigError


class MirroredPublisher:
    """A ROS publisher whose messages also go to a Foxglove channel (CDR, log time = stamp)."""

    def __init__(self, publisher, channel, clock):
        self.publisher, self._channel, self._clock = publisher, channel, clock

    def publish(self, msg):
        self.publisher.publish(msg)
        if self._channel.has_sinks():  # serialize only while a client subscribes
            self._channel.log(serialize_message(msg), log_time=self._clock.now().nanoseconds)


class FoxgloveServer:
    """The WebSocket server and one channel per mirrored topic."""

    def __init__(self, name, host, port):
        try:
            import foxglove
        except ImportError as exc:
            raise ConfigError(
                'foxglove.enabled',
                'needs the foxglove-sdk package: pip install ".[foxglove]"',
            ) from exc
        self._foxglove = foxglove
        self._context = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name=name, host=host, port=port, context=self._context
            )
        except Exception as exc:  # the SDK raises its own error types (address in use, ...)
            raise ConfigError('foxglove.port', f'cannot serve on {host}:{port}: {exc}') from exc
        self._channels = []

    @property
    def port(self):
        """The port actually served (``foxglove.port`` 0 picks a free one)."""
        return self.server.port

    def mirror(self, publisher, topic, msgtype, clock):
        """Return ``publisher`` wrapped so that it also serves fully qualified ``topic``."""
        text, type_hash = message_definition(msgtype)
        channel = self._foxglove.Channel(
            topic,
            schema=self._foxglove.Schema(
                name=msgtype, encoding='ros2msg', data=text.encode('utf-8')
            ),
            message_encoding='cdr',
            context=self._context,
            metadata={'topic_type_hash': type_hash},
        )
        self._channels.append(channel)
        return MirroredPublisher(publisher, channel, clock)

    def close(self):
        for channel in self._channels:
            channel.close()
        self._channels = []
        self.server.stop()
