"""batwing-param: list, get, set and describe a node's parameters (ros2cli stand-in).

    batwing-param list NODE                  parameter names
    batwing-param get NODE NAME              the value
    batwing-param set NODE NAME VALUE        VALUE read as YAML (as ``ros2 param set``): 10, 2.5,
                                             true, '[1.0, 2.0]', text
    batwing-param describe NODE NAME         type, description, range, read-only

Through the node's parameter services (rclpy's AsyncParameterClient), on the environment's
ROS_DOMAIN_ID and discovery range (``source scripts/env.sh``). Exit status: 0 done, 1 the
node refused the value (its reason printed), 2 no such node or parameter, or bad usage. Which
parameters are tunable at run time: the package READMEs (read-only ones are refused).
On a Jazzy install ``ros2 param ...`` does the same.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any, Sequence

from batwing_common import topics

TYPE_NAMES = {1: 'bool', 2: 'integer', 3: 'double', 4: 'string', 5: 'byte array',
              6: 'bool array', 7: 'integer array', 8: 'double array', 9: 'string array'}


def describe_text(d: Any) -> str:
    """The lines ``ros2 param describe`` prints for a ParameterDescriptor."""
    lines = [f'Parameter name: {d.name}', f'  Type: {TYPE_NAMES.get(d.type, d.type)}',
             f'  Description: {d.description}']
    if d.additional_constraints:
        lines.append(f'  Constraints: {d.additional_constraints}')
    for r in list(d.floating_point_range) + list(d.integer_range):
        lines.append(f'  Range: [{r.from_value}, {r.to_value}], step {r.step}')
    lines.append(f'  Read only: {str(bool(d.read_only)).lower()}')
    return '\n'.join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='batwing-param', description=__doc__.split('\n')[0])
    sub = ap.add_subparsers(dest='cmd', required=True)
    for cmd, extra in (('list', ()), ('get', ('name',)), ('set', ('name', 'value')),
                       ('describe', ('name',))):
        p = sub.add_parser(cmd)
        p.add_argument('node', help='node name, relative to --namespace (sim_node) or absolute '
                       '(/batwing/sim_node)')
        for a in extra:
            p.add_argument(a)
    ap.add_argument('--timeout', type=float, default=5.0, help='wait this long for the node [s]')
    ap.add_argument('--namespace', default=topics.NAMESPACE,
                    help='namespace a relative node name is in (default: the graph\'s, /batwing)')
    args = ap.parse_args(argv)

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter, get_parameter_value, parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient
    domain = int(os.environ.get('ROS_DOMAIN_ID', '0') or 0)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node(f'batwing_param_{os.getpid()}', context=context,
                             namespace=args.namespace)
    executor = SingleThreadedExecutor(context=context)
    try:
        client = AsyncParameterClient(node, args.node)
        if not client.wait_for_services(timeout_sec=args.timeout):
            print(f'batwing-param: node {args.node!r} not found (no parameter services within '
                  f'{args.timeout:g} s on ROS_DOMAIN_ID {domain})', file=sys.stderr)
            return 2

        def call(future: Any) -> Any:
            rclpy.spin_until_future_complete(node, future, executor=executor,
                                             timeout_sec=args.timeout)
            if not future.done() or future.result() is None:
                raise TimeoutError(f'no reply from {args.node} within {args.timeout:g} s')
            return future.result()
        try:
            if args.cmd == 'list':
                print('\n'.join(sorted(call(client.list_parameters()).result.names)))
                return 0
            if args.cmd == 'set':
                msg = Parameter(args.name).to_parameter_msg()
                msg.value = get_parameter_value(args.value)
                (res,) = call(client.set_parameters([msg])).results
                if not res.successful:
                    print(f'refused: {res.reason}', file=sys.stderr)
                    return 1
                print(f'{args.name} = {parameter_value_to_python(msg.value)!r}')
                return 0
            if args.cmd == 'get':
                values = call(client.get_parameters([args.name])).values
                if not values or values[0].type == 0:
                    print(f'batwing-param: {args.node} has no parameter {args.name!r}',
                          file=sys.stderr)
                    return 2
                print(repr(parameter_value_to_python(values[0])))
                return 0
            descriptors = call(client.describe_parameters([args.name])).descriptors
            if not descriptors:
                print(f'batwing-param: {args.node} has no parameter {args.name!r}',
                      file=sys.stderr)
                return 2
            print(describe_text(descriptors[0]))
            return 0
        except TimeoutError as exc:
            print(f'batwing-param: {exc}', file=sys.stderr)
            return 2
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


if __name__ == '__main__':
    sys.exit(main())
