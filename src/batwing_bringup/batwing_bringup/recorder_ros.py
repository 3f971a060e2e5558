"""rclpy-facing helpers of the recorder (also used by the player and the topic inspector).

QoS profiles to and from the rosbag2 metadata layout, the subscription QoS that receives from
every offered profile, message classes by type name, RIHS01 type hashes of the graph. (The
subscriptions are drained by :class:`batwing_common.drain.DrainedSubscriptions`.)
"""

from __future__ import annotations

import importlib
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from batwing_common.stamps import split_ns

from batwing_bringup.msgdefs import DefinitionError
from batwing_bringup.recorder import QosDict


def qos_dict(qos: QoSProfile) -> QosDict:
    """An rclpy QoS profile in the rosbag2 metadata v9 layout."""
    def t(d: Any) -> dict[str, int]:
        sec, nsec = split_ns(d.nanoseconds)
        return {'sec': sec, 'nsec': nsec}
    return {
        'history': qos.history.name.lower(), 'depth': int(qos.depth),
        'reliability': qos.reliability.name.lower(), 'durability': qos.durability.name.lower(),
        'deadline': t(qos.deadline), 'lifespan': t(qos.lifespan),
        'liveliness': qos.liveliness.name.lower(),
        'liveliness_lease_duration': t(qos.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
    }


def subscription_qos(offered: list[QoSProfile], depth: int) -> QoSProfile:
    """The QoS that receives from all ``offered`` publishers (rosbag2's adaptation)."""
    reliable = bool(offered) and all(q.reliability == ReliabilityPolicy.RELIABLE
                                     for q in offered)
    transient = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                      for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient
                    else DurabilityPolicy.VOLATILE))


def message_class(msgtype: str) -> type:
    """The Python class of ``pkg/msg/Name``; DefinitionError if the package is not installed."""
    pkg, kind, name = msgtype.split('/')
    try:
        return getattr(importlib.import_module(f'{pkg}.{kind}'), name)
    except (ImportError, AttributeError) as exc:
        raise DefinitionError(f'message type {msgtype} is not importable: {exc}') from exc


def type_hash_str(type_hash: Any) -> str:
    """``RIHS01_<hex>`` of a graph entity's type hash, "" when it has none."""
    if type_hash is None or getattr(type_hash, 'version', -1) != 1:
        return ''
    return 'RIHS01_' + bytes(type_hash.value).hex()
