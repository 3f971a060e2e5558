"""The workstation's side of the two-host test (tests/test_two_hosts.py), run in its namespace.

Waits for the rig's samples, sends a flap command, counts every /batwing/motor_currents sample
for ``--duration`` seconds, calls /batwing/stop, waits for RigStatus to report the motors off and
prints one JSON object: the sequence numbers' first/last/count/gaps, the commanded frequency the
rig reported, and the stop reply.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
from batwing_common.topics import NAMESPACE, STOP, full


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('--duration', type=float, default=30.0)
    ap.add_argument('--frequency', type=float, default=2.0)
    ap.add_argument('--timeout', type=float, default=60.0)
    a = ap.parse_args()

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.serialization import deserialize_message

    from batwing_common.drain import DrainedSubscriptions
    from batwing_common.qos import COMMANDS, SAMPLES, STATUS, with_depth
    from batwing_msgs.msg import FlapCommand, MotorCurrents, RigStatus
    from batwing_testing import hold, wait_until   # this script's folder: tests/
    from std_srvs.srv import Trigger

    rclpy.init()
    node = rclpy.create_node('two_host_probe', namespace=NAMESPACE)   # as the graph's nodes
    lock = threading.Lock()
    seqs: list[int] = []
    counting = threading.Event()
    status: dict[str, RigStatus] = {}

    def on_sample(_key: object, data: bytes, _info: dict) -> None:
        if counting.is_set():
            msg = deserialize_message(data, MotorCurrents)
            with lock:
                seqs.append(msg.seq)

    def on_status(msg: RigStatus) -> None:
        with lock:
            status['last'] = msg

    # samples drained from DDS by a thread of their own, as the recorder does
    drain = DrainedSubscriptions(node.context, 'two_host_probe_samples', on_sample).start()
    drain.add('rig', MotorCurrents, node.resolve_topic_name('motor_currents'),
              with_depth(SAMPLES, 10 * SAMPLES.depth))
    node.create_subscription(RigStatus, 'rig_status', on_status, STATUS)
    pub = node.create_publisher(FlapCommand, 'flap_command', COMMANDS)
    stop = node.create_client(Trigger, 'stop')
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    spinner = threading.Thread(target=ex.spin, daemon=True)
    spinner.start()

    def last() -> RigStatus | None:
        with lock:
            return status.get('last')

    result: dict[str, object] = {}
    try:
        wait_until(lambda: (s := last()) is not None and s.link_state == RigStatus.LINK_UP,
                   a.timeout, what='RigStatus LINK_UP from the rig host')
        wait_until(lambda: pub.get_subscription_count() > 0, a.timeout,
                   what='the driver subscribed')
        counting.set()
        cmd = FlapCommand(enable=True, frequency_hz=a.frequency, ramp_s=0.5)
        pub.publish(cmd)
        wait_until(lambda: (s := last()) is not None and s.motors_enabled
                   and abs(s.commanded_frequency_hz - a.frequency) < 1e-6, 10.0,
                   what='the rig to take the command')
        result['commanded_frequency_hz'] = last().commanded_frequency_hz
        hold(a.duration, 'the measurement window: every sample in it is counted')
        counting.clear()
        assert stop.wait_for_service(timeout_sec=10.0), f'{full(STOP)} not found'
        future = stop.call_async(Trigger.Request())
        wait_until(future.done, 10.0, what=f'{full(STOP)} reply')
        result['stop_success'] = bool(future.result().success)
        wait_until(lambda: (s := last()) is not None and not s.motors_enabled, 5.0,
                   what='RigStatus motors off after the stop')
        result['motors_enabled_after_stop'] = last().motors_enabled
    except (TimeoutError, AssertionError) as exc:
        result['error'] = str(exc)
    finally:
        with lock:
            got = list(seqs)
        gaps = sum(max(0, b - a - 1) for a, b in zip(got, got[1:]))
        result.update(samples=len(got), first_seq=got[0] if got else None,
                      last_seq=got[-1] if got else None, gaps=gaps,
                      out_of_order=sum(1 for a, b in zip(got, got[1:]) if b <= a))
        print(json.dumps(result), flush=True)
        drain.close()
        ex.shutdown(timeout_sec=1.0)
        spinner.join(2.0)  # the spin thread off the node before it is destroyed
        node.destroy_node()
        rclpy.try_shutdown()
    return 1 if 'error' in result else 0


if __name__ == '__main__':
    sys.exit(main())
