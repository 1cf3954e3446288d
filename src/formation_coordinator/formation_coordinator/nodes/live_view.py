"""Live view: the running graph in Foxglove, over the Foxglove WebSocket protocol, without a bridge.

A Foxglove WebSocket server (foxglove-sdk) on ``address:port`` (default ``0.0.0.0:8765``)
advertises every topic of the graph as a channel with ``cdr`` encoding and its ``ros2msg``
schema (the recorder's text, :func:`formation_bag.msgtypes.message_definition`), and forwards
the raw CDR bytes of the topics that clients subscribe to, as they arrive, without decoding
them. A topic is subscribed in ROS (``raw=True``) only while at least one client subscribes to
it, so the node costs one topic discovery every ``discovery_period_s`` when nobody watches.

Open it in Foxglove (desktop app or https://app.foxglove.dev): "Open connection", Foxglove
WebSocket, ``ws://HOST:8765``; the layout ``config/foxglove_layout.json`` shows
``/formation/markers`` in the 3-D panel and F(t), s0 and rho_a in plots. Message log times are the
node's clock (sim time in a lock-step run).
"""

from __future__ import annotations

import threading

import foxglove
from foxglove.websocket import ChannelView, Client
from rclpy.node import Node
from rclpy.qos import QoSProfile

from formation_bag.msgtypes import message_class, message_definition
from formation_ros.node_main import ParameterReader, main_for
from formation_ros.qos import RECORDER_QOS

from .config import LiveViewConfig
from .recorder import subscription_qos

#: ROS-internal topics that are not part of the graph's data.
INTERNAL_TOPICS = ('/rosout', '/parameter_events')


class _Listener(foxglove.websocket.ServerListener):
    """Counts client subscriptions per channel (called on the server's thread)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.subscribers: dict[int, set[int]] = {}       # channel id -> client ids

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        with self.lock:
            self.subscribers.setdefault(channel.id, set()).add(client.id)

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        with self.lock:
            self.subscribers.get(channel.id, set()).discard(client.id)

    def wanted(self) -> set[int]:
        with self.lock:
            return {cid for cid, clients in self.subscribers.items() if clients}


def read_config(p: ParameterReader) -> LiveViewConfig:
    """Declare the live_view node's parameters and build its config."""
    return LiveViewConfig(
        address=p.get('address', '0.0.0.0', 'interface to serve the Foxglove WebSocket on (0.0.0.0: every one)'),
        port=p.get('port', 8765, 'TCP port of the Foxglove WebSocket server (0: any free port)', low=0, high=65535),
        discovery_period_s=p.get('discovery_period_s', 0.5, 'period of topic discovery and subscription updates [s]',
                                 low=0.0),
    )


class LiveViewNode(Node):
    """Serves the graph's topics to Foxglove clients (see the module docstring); ``kwargs`` go to :class:`Node`."""

    def __init__(self, **kwargs) -> None:
        super().__init__('live_view', **kwargs)
        self.config = cfg = read_config(ParameterReader(self))
        self._listener = _Listener()
        self.server = foxglove.start_server(name='formation live view', host=cfg.address, port=cfg.port,
                                            server_listener=self._listener)
        self._channels: dict[str, foxglove.Channel | None] = {}
        self._types: dict[str, str] = {}
        self._by_id: dict[int, str] = {}
        self._forwarding = {}
        self.forwarded = 0
        self._update()
        self.create_timer(cfg.discovery_period_s, self._update)
        self.get_logger().info(f'Foxglove WebSocket on ws://{cfg.address}:{self.server.port} '
                               f'(discovery every {cfg.discovery_period_s} s)')

    def _update(self) -> None:
        """Advertise new topics; subscribe to what clients want, unsubscribe from what they left."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self._channels or topic in INTERNAL_TOPICS or not self.get_publishers_info_by_topic(topic):
                continue
            msgtype = types[0]
            try:
                text = message_definition(msgtype)
            except LookupError as exc:
                self.get_logger().warn(f'not serving {topic}: {exc}')
                self._channels[topic] = None
                continue
            channel = foxglove.Channel(topic, message_encoding='cdr',
                                       schema=foxglove.Schema(name=msgtype, encoding='ros2msg',
                                                              data=text.encode('utf-8')))
            self._channels[topic] = channel
            self._types[topic] = msgtype
            self._by_id[channel.id()] = topic
        wanted = {self._by_id[cid] for cid in self._listener.wanted() if cid in self._by_id}
        for topic in wanted - set(self._forwarding):
            channel = self._channels[topic]
            self._forwarding[topic] = self.create_subscription(
                message_class(self._types[topic]), topic, lambda data, channel=channel: self._forward(channel, data),
                _qos_for(self.get_publishers_info_by_topic(topic)), raw=True)
        for topic in set(self._forwarding) - wanted:
            self.destroy_subscription(self._forwarding.pop(topic))

    def _forward(self, channel: foxglove.Channel, data: bytes) -> None:
        channel.log(data, log_time=self.get_clock().now().nanoseconds)
        self.forwarded += 1

    def destroy_node(self) -> None:
        self.server.stop()
        super().destroy_node()


def _qos_for(publishers) -> QoSProfile:
    """A subscription every publisher matches (best effort if any publisher is), volatile: a viewer
    wants what happens from now on, not the writers' kept history."""
    return subscription_qos([info.qos_profile for info in publishers], history=False) if publishers else RECORDER_QOS


main = main_for(LiveViewNode, 'live_view')
