"""Integration: a Foxglove WebSocket client watches a running graph through the live_view node.

The client speaks the Foxglove WebSocket protocol (it offers ``foxglove.websocket.v1`` and
``foxglove.sdk.v1``, the name foxglove-sdk 0.30 gives the same protocol), receives the
advertisement of every graph topic, subscribes to ``/formation/status`` and ``/robot_1/pose``,
decodes the CDR it receives with rosbags from the advertised ``ros2msg`` schema, and finds the
values the bag recorded for the same stamps.
"""

from __future__ import annotations

import asyncio
import json
import struct
import threading

import numpy as np
import pytest
import websockets
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from formation_bag.reader import read_bag
from formation_coordinator.runner import RunFailed, RunOptions, run_scenario
from formation_ros import names

from .graph_helpers import CONFIG, processes_mentioning
from .ports import PortTaken, live_view_port_taken, on_free_port

pytestmark = pytest.mark.integration

SUBPROTOCOLS = ['foxglove.websocket.v1', 'foxglove.sdk.v1']
WATCHED = ['/formation/status', '/robot_1/pose']
#: A subscription that brought no message for this long is sent again [s] (see watch()).
RESUBSCRIBE_S = 2.0


async def watch(port: int, done: threading.Event, seen: dict) -> None:
    """Connect (retrying until the server is up), record advertisements, subscribe, collect messages."""
    while True:
        try:
            ws = await websockets.connect(f'ws://127.0.0.1:{port}', subprotocols=SUBPROTOCOLS, open_timeout=2)
            break
        except (OSError, websockets.exceptions.InvalidHandshake, asyncio.TimeoutError):
            if done.is_set():
                return
            await asyncio.sleep(0.2)
    seen['subprotocol'] = ws.subprotocol
    channels, subscribed = {}, {}                       # channel id -> channel; subscription id -> channel id
    asked: dict[int, float] = {}                        # channel id -> when last subscribed [s; loop time]
    heard: set[int] = set()                             # channel ids a message came on
    loop = asyncio.get_running_loop()

    async def subscribe(chs) -> None:
        subs = [{'id': len(subscribed) + k + 1, 'channelId': ch['id']} for k, ch in enumerate(chs)]
        for sub, ch in zip(subs, chs):
            subscribed[sub['id']] = ch['id']
            asked[ch['id']] = loop.time()
        await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))

    async with ws:
        while not done.is_set():
            # A subscription that brought nothing for RESUBSCRIBE_S is sent again: foxglove-sdk 0.30.3
            # answered one made right after the channel's advertisement with "attempted to subscribe to
            # unknown channel" (its log) and sent nothing on it, as a viewer's user would then retry.
            late = [channels[cid] for cid, at in asked.items() if cid not in heard and loop.time() - at > RESUBSCRIBE_S]
            if late:
                await subscribe(late)
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=0.5)
            except asyncio.TimeoutError:
                continue
            except websockets.exceptions.ConnectionClosed:
                break
            if isinstance(frame, str):
                op = json.loads(frame)
                if op['op'] == 'advertise':
                    for ch in op['channels']:
                        channels[ch['id']] = ch
                        seen['advertised'][ch['topic']] = ch
                want = [ch for ch in channels.values() if ch['topic'] in WATCHED and ch['id'] not in asked]
                if want:
                    await subscribe(want)
            elif frame[0] == 0x01:                       # message data: op, subscription id, log time, payload
                _, sub_id, _ = struct.unpack_from('<BIQ', frame)
                ch = channels[subscribed[sub_id]]
                heard.add(ch['id'])
                seen['messages'].append((ch['topic'], ch['schemaName'], ch['schema'], bytes(frame[13:])))


def test_live_view_serves_the_graph_to_a_foxglove_client(tmp_path):
    def attempt(port: int) -> tuple:
        """The run with its live view on ``port`` and a client watching it; PortTaken if the live
        view could not bind the port (what the client saw then was another server's)."""
        out = tmp_path / f'run-{port}'
        seen = {'advertised': {}, 'messages': []}
        done = threading.Event()
        client = threading.Thread(target=lambda: asyncio.run(watch(port, done, seen)), daemon=True)
        client.start()
        try:
            # 8 s of wall time (real time): the viewer subscribes to a topic within a discovery period or
            # two of its advertisement, and a 4 s run (2 x real time) once forwarded no pose at all in CI.
            run_scenario(CONFIG / 'triangle.yaml', RunOptions(out_dir=out, duration=8.0, quiet=True, live_port=port,
                                                              real_time_factor=1.0))
        except RunFailed as exc:
            if live_view_port_taken(out / 'logs'):
                raise PortTaken(str(exc).splitlines()[0]) from None
            raise
        finally:
            done.set()
            client.join(timeout=10)
        return out, seen
    out, seen = on_free_port(attempt)
    assert processes_mentioning(str(out)) == []
    assert seen.get('subprotocol') in SUBPROTOCOLS
    graph_topics = [names.LEADER_STATE, names.SENSING_GRAPH, names.FORMATION_STATUS, '/clock',
                    *(t for i in (1, 2, 3) for t in names.robot_topics(i))]
    missing = [t for t in graph_topics if t not in seen['advertised']]
    assert missing == [], missing
    for topic in graph_topics:
        ch = seen['advertised'][topic]
        assert ch['encoding'] == 'cdr' and ch['schemaEncoding'] == 'ros2msg', ch

    store = get_typestore(Stores.EMPTY)
    decoded = {topic: {} for topic in WATCHED}
    for topic, schema_name, schema, data in seen['messages']:
        if schema_name not in store.types:
            store.register(get_types_from_msg(schema, schema_name))
        msg = store.deserialize_cdr(data, schema_name)
        decoded[topic][(msg.header.stamp.sec, msg.header.stamp.nanosec)] = msg
    assert len(decoded['/robot_1/pose']) >= 20 and len(decoded['/formation/status']) >= 10, \
        {t: len(v) for t, v in decoded.items()}

    recorded = {topic: {} for topic in WATCHED}
    for topic, _, _, msg in read_bag(out / 'bag', topics=WATCHED):
        recorded[topic][(msg.header.stamp.sec, msg.header.stamp.nanosec)] = msg
    for stamp, live in decoded['/robot_1/pose'].items():
        bag = recorded['/robot_1/pose'][stamp]
        assert (live.pose.position.x, live.pose.position.y) == (bag.pose.position.x, bag.pose.position.y)
    for stamp, live in decoded['/formation/status'].items():
        bag = recorded['/formation/status'][stamp]
        np.testing.assert_equal((live.formation_value_reference, live.graph_class, live.s0),
                                (bag.formation_value_reference, bag.graph_class, bag.s0))
