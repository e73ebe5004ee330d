"""Messages between the simulator and the CAVs' processes over DDS (Eclipse Cyclone DDS, ROS 2's middleware).

One :class:`Bus` per process, one DDS domain participant each, on the loopback interface only (unicast
discovery at 127.0.0.1, no multicast, no daemon: :data:`LOOPBACK_CONFIG`). Every topic name carries the
deployment's session id, so two deployments on one machine never read each other's messages. Topics:

- ``perception_<k>``: simulator -> CAV ``k`` only: its observation and its perceived scene, each cycle;
- ``intent``: CAV -> CAVs (V2V): the proposed action and the attention row (Algorithm 1's input);
- ``plan``: CAV -> CAVs and simulator (V2V): the inspected action and its plan (Algorithm 2's output).

A message is a :class:`Packet`: the cycle, the sender and a payload of named arrays and a JSON header
(:func:`pack`, :func:`unpack`), sent as chunks of :data:`CHUNK` bytes. The QoS is reliable, history 32,
volatile: a late subscriber gets nothing old.
"""

import json
import os
import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

# Cyclone DDS on loopback: unicast discovery of the participants of this machine, no multicast, no daemon
LOOPBACK_CONFIG = (
    "<CycloneDDS><Domain><General><Interfaces><NetworkInterface name='lo'/></Interfaces>"
    "<AllowMulticast>false</AllowMulticast></General><Discovery><ParticipantIndex>auto</ParticipantIndex>"
    "<MaxAutoParticipantIndex>60</MaxAutoParticipantIndex><Peers><Peer address='127.0.0.1'/></Peers>"
    "</Discovery></Domain></CycloneDDS>")
HISTORY = 32
CHUNK = 1024  # [bytes] a payload travels as fixed-size chunks: Cyclone's Python layer copies each whole (a
# sequence of single octets it packs one by one, most of a 20 Hz cycle for the four perceptions)
os.environ["CYCLONEDDS_URI"] = LOOPBACK_CONFIG  # read when this process's first participant is created

from cyclonedds.core import InstanceState, Policy, Qos, ReadCondition, SampleState, ViewState, WaitSet  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import array, int32, int64, sequence, uint8  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402


@dataclass
class Packet(IdlStruct, typename="sb3_magaddpg::Packet"):
    """One deployment message: the cycle it belongs to, its sender and its :func:`pack` payload."""

    cycle: int64
    sender: int32
    payload: sequence[array[uint8, CHUNK]]  # the pack() bytes, zero-padded to whole chunks


def pack(meta: dict[str, Any], arrays: dict[str, np.ndarray] | None = None) -> bytes:
    """A payload: a JSON header (``meta`` and the arrays' dtypes and shapes), then the arrays' bytes."""
    specs, chunks, offset = {}, [], 0
    for name, value in (arrays or {}).items():
        array = np.ascontiguousarray(value)
        specs[name] = [array.dtype.str, list(array.shape), offset]
        chunks.append(array.tobytes())
        offset += array.nbytes
    head = json.dumps({"meta": meta, "arrays": specs}).encode()
    return len(head).to_bytes(4, "little") + head + b"".join(chunks)


def unpack(payload: bytes) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The ``meta`` and arrays of a :func:`pack` payload (the arrays are copies)."""
    size = int.from_bytes(payload[:4], "little")
    head = json.loads(payload[4 : 4 + size])
    body = memoryview(payload)[4 + size :]
    arrays = {}
    for name, (dtype, shape, offset) in head["arrays"].items():
        count = int(np.prod(shape)) if shape else 1
        arrays[name] = np.frombuffer(body, dtype=np.dtype(dtype), count=count, offset=offset).reshape(shape).copy()
    return head["meta"], arrays


@dataclass
class Message:
    """A received packet: its cycle, sender, header, arrays and the (monotonic) time it was taken."""

    cycle: int
    sender: int
    meta: dict[str, Any]
    arrays: dict[str, np.ndarray]
    received: float


class Bus:
    """A DDS participant with the deployment's topics: write to some, read from others.

    :param session: the deployment's id (in every topic name)
    :param writes: topic names this process writes (``perception_0``, ``intent``, ``plan``...)
    :param reads: topic names this process reads
    :param domain: the DDS domain id
    """

    def __init__(self, session: str, writes: Iterable[str], reads: Iterable[str], domain: int = 0) -> None:
        qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(HISTORY),
                  Policy.Durability.Volatile)
        self.participant = DomainParticipant(domain)
        topics: dict[str, Any] = {}

        def topic(name: str) -> Any:
            if name not in topics:
                topics[name] = Topic(self.participant, f"magaddpg_{session}_{name}", Packet, qos=qos)
            return topics[name]

        self.writers = {name: DataWriter(self.participant, topic(name), qos=qos) for name in writes}
        self.readers = {name: DataReader(self.participant, topic(name), qos=qos) for name in reads}
        self.waitset = WaitSet(self.participant)
        for reader in self.readers.values():
            self.waitset.attach(ReadCondition(reader, SampleState.Any | ViewState.Any | InstanceState.Any))

    def send(self, topic: str, cycle: int, sender: int, meta: dict[str, Any],
             arrays: dict[str, np.ndarray] | None = None) -> None:
        """Write one packet on ``topic``."""
        payload = pack(meta, arrays)
        payload += bytes(-len(payload) % CHUNK)  # (unpack reads by the header's offsets: the padding is ignored)
        chunks = [payload[k : k + CHUNK] for k in range(0, len(payload), CHUNK)]
        self.writers[topic].write(Packet(cycle=int(cycle), sender=int(sender), payload=chunks))

    def take(self, topic: str) -> list[Message]:
        """Every packet waiting on ``topic``, decoded, stamped with the time it was taken."""
        now = time.monotonic()
        return [Message(int(p.cycle), int(p.sender), *unpack(b"".join(p.payload)), now)
                for p in self.readers[topic].take(N=HISTORY)]

    def wait(self, until: float) -> None:
        """Block until a packet arrives on any topic read, or until the monotonic time ``until``."""
        left = until - time.monotonic()
        if left > 0:
            self.waitset.wait(duration(microseconds=max(int(left * 1e6), 1)))

    def matched(self, topic: str) -> int:
        """How many readers the writer of ``topic`` has found (DDS discovery)."""
        return len(self.writers[topic].get_matched_subscriptions())


class Inbox:
    """The packets of one topic, kept from the cycle being decided on (later cycles' packets can come first).

    :param bus: the process's bus
    :param topic: a topic it reads
    """

    def __init__(self, bus: Bus, topic: str) -> None:
        self.bus, self.topic = bus, topic
        self.messages: list[Message] = []
        self.stale = 0  # packets of a cycle already over when they were taken (late)

    def gather(self, cycle: int, senders: set[int], until: float) -> dict[int, Message]:
        """The packets of ``cycle`` from ``senders``: as soon as all are in, or what is in at the time ``until``."""
        while True:
            fresh = self.bus.take(self.topic)
            self.stale += sum(m.cycle < cycle for m in fresh)
            self.messages = [m for m in self.messages + fresh if m.cycle >= cycle]
            got = {m.sender: m for m in self.messages if m.cycle == cycle and m.sender in senders}
            if len(got) == len(senders) or time.monotonic() >= until:
                return got
            self.bus.wait(until)


__all__ = ["CHUNK", "HISTORY", "LOOPBACK_CONFIG", "Bus", "Inbox", "Message", "Packet", "pack", "unpack"]
