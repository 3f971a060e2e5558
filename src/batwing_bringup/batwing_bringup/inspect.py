"""batwing-topic: list, echo, hz and info of topics on rclpy's graph API (ros2cli stand-in).

    batwing-topic list [-t]                  topics (with types)
    batwing-topic info TOPIC                 type, publishers and subscribers with their QoS
    batwing-topic echo TOPIC [-n N]          print messages (YAML-like); -n stops after N
    batwing-topic hz TOPIC [-w S] [-n N]     receive rate every S seconds; N reports then exit

Uses the environment's ROS_DOMAIN_ID and discovery range (``source scripts/env.sh``). On a
Jazzy install ``ros2 topic ...`` does the same.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any, Sequence


def to_plain(msg: Any) -> Any:
    """A message as nested dicts/lists of Python values (for printing)."""
    if hasattr(msg, 'get_fields_and_field_types'):
        return {name: to_plain(getattr(msg, name)) for name in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple)):
        return [to_plain(x) for x in msg]
    if hasattr(msg, 'tolist'):
        return msg.tolist()
    if isinstance(msg, bytes):
        return list(msg)
    return msg


def format_plain(value: Any, indent: int = 0) -> str:
    """YAML-like text of :func:`to_plain` output."""
    pad = '  ' * indent
    if isinstance(value, dict):
        lines = []
        for k, v in value.items():
            if isinstance(v, dict) and v:
                lines.append(f'{pad}{k}:\n{format_plain(v, indent + 1)}')
            else:
                lines.append(f'{pad}{k}: {_scalar(v)}')
        return '\n'.join(lines)
    return pad + _scalar(value)


def _scalar(v: Any) -> str:
    if isinstance(v, str):
        return repr(v)
    if isinstance(v, list) and v and isinstance(v[0], dict):
        return '[' + ', '.join('{' + ', '.join(f'{k}: {_scalar(x)}' for k, x in d.items())
                               + '}' for d in v) + ']'
    return str(v)


def _wait_for_type(node: Any, topic: str, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for name, types in node.get_topic_names_and_types():
            if name == topic and types:
                return types[0]
        time.sleep(0.1)
    raise SystemExit(f'batwing-topic: topic {topic} not seen within {timeout_s:.0f} s')


def _sub_qos(node: Any, topic: str) -> Any:
    from batwing_bringup.recorder_node import subscription_qos
    offered = [i.qos_profile for i in node.get_publishers_info_by_topic(topic)]
    return subscription_qos(offered, 100)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='batwing-topic', description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest='cmd', required=True)
    p_list = sub.add_parser('list', help='list topics')
    p_list.add_argument('-t', '--show-types', action='store_true')
    p_info = sub.add_parser('info', help='type, publishers, subscribers')
    p_info.add_argument('topic')
    p_echo = sub.add_parser('echo', help='print messages')
    p_echo.add_argument('topic')
    p_echo.add_argument('-n', '--count', type=int, default=0, help='stop after N (0: never)')
    p_hz = sub.add_parser('hz', help='receive rate')
    p_hz.add_argument('topic')
    p_hz.add_argument('-w', '--window', type=float, default=1.0, help='report period [s]')
    p_hz.add_argument('-n', '--reports', type=int, default=0, help='stop after N reports')
    p_list.add_argument('--wait', type=float, default=2.0, help='discovery time [s]')
    for p in (p_info, p_echo, p_hz):
        p.add_argument('--wait', type=float, default=10.0,
                       help='how long to wait for the topic to appear [s]')
    args = ap.parse_args(list(sys.argv[1:] if argv is None else argv))

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node

    from batwing_bringup.recorder_node import message_class
    rclpy.init(args=None)
    node = Node('_batwing_topic')
    try:
        if args.cmd == 'list':
            # discovery: the graph fills in over --wait; while no other node is seen at all
            # (a participant restarted on the same port can take longer), up to 10 s more
            deadline = time.monotonic() + args.wait
            extended = deadline + 10.0
            while True:
                now = time.monotonic()
                others = [n for n in node.get_node_names() if n != node.get_name()]
                if now >= extended or (now >= deadline and others):
                    break
                time.sleep(0.1)
            for name, types in sorted(node.get_topic_names_and_types()):
                print(f'{name} [{", ".join(types)}]' if args.show_types else name)
            return 0
        msgtype = _wait_for_type(node, args.topic, args.wait)
        if args.cmd == 'info':
            time.sleep(0.5)  # the other endpoints of the topic
            print(f'Type: {msgtype}')
            for label, infos in (('Publisher', node.get_publishers_info_by_topic(args.topic)),
                                 ('Subscription',
                                  node.get_subscriptions_info_by_topic(args.topic))):
                print(f'{label} count: {len(infos)}')
                for i in infos:
                    q = i.qos_profile
                    print(f'  {i.node_namespace.rstrip("/")}/{i.node_name}: '
                          f'{q.reliability.name.lower()}, {q.durability.name.lower()}, '
                          f'{q.history.name.lower()} {q.depth}')
            return 0
        cls = message_class(msgtype)
        state = {'n': 0, 'times': []}
        if args.cmd == 'echo':
            def on_msg(msg: Any) -> None:
                print(format_plain(to_plain(msg)) + '\n---', flush=True)
                state['n'] += 1
                if args.count and state['n'] >= args.count:
                    raise SystemExit(0)
            node.create_subscription(cls, args.topic, on_msg, _sub_qos(node, args.topic))
        else:
            def on_raw(_msg: Any) -> None:
                state['times'].append(time.monotonic())

            def report() -> None:
                times, state['times'] = state['times'], []
                state['n'] += 1
                if len(times) >= 2:
                    dt = [b - a for a, b in zip(times, times[1:])]
                    mean = sum(dt) / len(dt)
                    std = (sum((d - mean) ** 2 for d in dt) / len(dt)) ** 0.5
                    print(f'average rate: {1.0 / mean:.3f} Hz  (n={len(times)}, '
                          f'min {min(dt) * 1e3:.2f} ms, max {max(dt) * 1e3:.2f} ms, '
                          f'std {std * 1e3:.2f} ms)', flush=True)
                else:
                    print(f'{len(times)} messages in the last {args.window:.1f} s', flush=True)
                if args.reports and state['n'] >= args.reports:
                    raise SystemExit(0)
            node.create_subscription(cls, args.topic, on_raw, _sub_qos(node, args.topic),
                                     raw=True)
            node.create_timer(args.window, report)
        try:
            rclpy.spin(node)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except SystemExit as done:
            return int(done.code or 0)
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
