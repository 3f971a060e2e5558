#!/usr/bin/env python3
"""The rclpy floor of the main job's graph (#23): bare rclpy processes carrying the graph's
topics at the graph's rates, one process per node of the graph, with nothing else in them.

Not a benchmark of its own: ``graph_timing.py`` starts one process per role after each graph
run, at the same rate, for the same time, and reads their CPU as each node's floor (what rclpy
and DDS cost for that node's publications and subscriptions alone). Each role publishes and
subscribes what its node does, in the cheapest way rclpy offers (so the floor is rclpy's
cost, not the nodes' way of using it):

- publishing: a paced thread (``time.sleep`` to absolute deadlines, one wake-up per period)
  hands pre-serialised CDR bytes of the node's real messages to ``Publisher.publish(bytes)``
  (no conversion, no serialisation in Python);
- subscribing: raw ``take_message`` polls (CDR bytes, no deserialisation), every
  drain period of the node it stands for (the recorder's 20 ms, analysis' 10 ms, the probe's
  20 ms), or, as the twin's, blocked in an rcl wait set until a message comes;
- low-rate topics (rig_status 10 Hz, /diagnostics 1 Hz, flap_command 1 Hz) by the same thread.

Roles (topics relative to /batwing): ``driver`` (motor_currents at the rate, rig_status; reads
flap_command), ``sim`` (reads motor_currents, publishes the five sim topics per rig sample
taken, in its taking thread, as the measured drive does; reads flap_command, rig_status),
``analysis`` (reads motor_currents and sim/motor_currents every 10 ms, publishes
analysis/lowpass/rig and /twin, one per message read), ``recorder`` (reads every sample topic,
rig_status, flap_command, /diagnostics), ``profile`` (flap_command at 1 Hz; reads rig_status),
``probe`` (the bench's probe: reads motor_currents, sim/joint_states, sim/wing_state every
20 ms).

    python bench/_rclpy_floor.py --role driver --rate 1000 --seconds 10 --domain 40

Prints ``READY`` once its endpoints and threads are up, one JSON line at the end: the role,
messages published and taken.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from batwing_common.topics import NAMESPACE

NS = NAMESPACE
SAMPLE_TOPICS = ('motor_currents', 'sim/joint_states', 'sim/aero_wrench', 'sim/tip',
                 'sim/motor_currents', 'sim/wing_state', 'analysis/lowpass/rig',
                 'analysis/lowpass/twin')


def _messages() -> dict[str, tuple[type, bytes]]:
    """topic (relative) -> (type, CDR bytes of a real message of the graph)."""
    from rclpy.serialization import serialize_message

    from batwing_msgs.msg import FlapCommand, MotorCurrents, RigStatus
    from batwing_sim import conversions
    from batwing_sim.params import load_params
    from batwing_sim.twin import Twin
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import PointStamped, WrenchStamped
    from sensor_msgs.msg import JointState

    from batwing_msgs.msg import WingState
    p = load_params(None)
    twin = Twin(p, dt_s=0.0025, t0_s=0.0, max_frequency_hz=6.0)
    twin.command(True, 2.5, 0.0, 0.0)
    sim = conversions.SampleCdr(p.ratio_3, p.ratio_4, 'batwing_base').fill(
        twin.advance_to(0.5), 500_000_000)
    rig = MotorCurrents(source='rig', seq=7, device_time_s=1.0, upstroke_raw_a=0.3,
                        downstroke_raw_a=0.2, upstroke_filtered_a=0.3,
                        downstroke_filtered_a=0.2, filter_cutoff_hz=40.0, filter_order=2,
                        motor_duty=0.4, flap_phase_rad=1.0)
    status = RigStatus()
    diag = DiagnosticArray(status=[DiagnosticStatus(
        name='floor', message='ok', values=[KeyValue(key=f'k{i}', value='1.0')
                                            for i in range(12)])])
    out = {'motor_currents': (MotorCurrents, serialize_message(rig)),
           'rig_status': (RigStatus, serialize_message(status)),
           'flap_command': (FlapCommand, serialize_message(FlapCommand(
               enable=True, frequency_hz=2.5, ramp_s=1.0))),
           '/diagnostics': (DiagnosticArray, serialize_message(diag)),
           'analysis/lowpass/rig': (MotorCurrents, serialize_message(rig)),
           'analysis/lowpass/twin': (MotorCurrents, serialize_message(rig))}
    for (topic, cls), data in zip((('sim/joint_states', JointState),
                                   ('sim/aero_wrench', WrenchStamped),
                                   ('sim/tip', PointStamped),
                                   ('sim/motor_currents', MotorCurrents),
                                   ('sim/wing_state', WingState)), sim):
        out[topic] = (cls, bytes(data))
    return out


#: role -> (topics published at the rate, at 10 Hz, at 1 Hz; topics read; drain period [s])
ROLES = {
    'driver': (('motor_currents',), ('rig_status',), ('/diagnostics',), ('flap_command',),
               0.02),
    'sim': (('sim/joint_states', 'sim/aero_wrench', 'sim/tip', 'sim/motor_currents',
             'sim/wing_state'), (), ('/diagnostics',),
            ('motor_currents', 'flap_command', 'rig_status'), 0.0),
    'analysis': (('analysis/lowpass/rig', 'analysis/lowpass/twin'), (), ('/diagnostics',),
                 ('motor_currents', 'sim/motor_currents'), 0.01),
    'recorder': ((), (), ('/diagnostics',),
                 SAMPLE_TOPICS + ('rig_status', 'flap_command', '/diagnostics'), 0.02),
    'profile': ((), (), ('flap_command',), ('rig_status',), 0.02),
    'probe': ((), (), (), ('motor_currents', 'sim/joint_states', 'sim/wing_state'), 0.02),
}


#: role -> {topic read: topics published once per message of it, in the taking thread} (the
#: twin's measured drive; analysis' low-pass copies, in its 10 ms passes)
TRIGGERED = {'sim': {'motor_currents': ('sim/joint_states', 'sim/aero_wrench', 'sim/tip',
                                        'sim/motor_currents', 'sim/wing_state')},
             'analysis': {'motor_currents': ('analysis/lowpass/rig',),
                          'sim/motor_currents': ('analysis/lowpass/twin',)}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--role', required=True, choices=sorted(ROLES))
    ap.add_argument('--rate', type=float, default=500.0)
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--domain', type=int, default=40)
    args = ap.parse_args()
    import rclpy

    from batwing_common.qos import COMMANDS, SAMPLES, STATUS
    msgs = _messages()
    fast, ten, one, reads, drain_s = ROLES[args.role]

    def qos(topic: str):
        return (SAMPLES if topic in SAMPLE_TOPICS else COMMANDS if topic == 'flap_command'
                else 10 if topic == '/diagnostics' else STATUS)

    def name(topic: str) -> str:
        return topic if topic.startswith('/') else f'{NS}/{topic}'
    rclpy.init(domain_id=args.domain)
    node = rclpy.create_node(f'floor_{args.role}')
    pubs = {t: node.create_publisher(msgs[t][0], name(t), qos(t)) for t in fast + ten + one}
    subs = [node.create_subscription(msgs[t][0], name(t), lambda m: None, qos(t), raw=True)
            for t in reads]
    stop = threading.Event()
    counts = {'published': 0, 'taken': 0}

    def publish() -> None:
        # paced at the fastest rate it has topics of (the sample rate, 10 Hz or 1 Hz)
        rate = args.rate if paced else 10.0 if ten else 1.0
        period = 1.0 / rate
        t0 = time.monotonic()
        k = 0
        while not stop.is_set():
            k += 1
            due = t0 + k * period
            wait = due - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            for t in paced:
                pubs[t].publish(msgs[t][1])
            n = len(paced)
            if ten and k % max(1, int(rate / 10)) == 0:
                for t in ten:
                    pubs[t].publish(msgs[t][1])
                n += len(ten)
            if one and k % max(1, int(rate)) == 0:
                for t in one:
                    pubs[t].publish(msgs[t][1])
                n += len(one)
            counts['published'] += n

    # the twin's role publishes its five topics per rig sample taken, in the taking thread (as
    # sim_node's measured drive); the others pace their publications on their own clock
    triggers = {id(subs[reads.index(t)]): outs for t, outs in TRIGGERED.get(args.role,
                                                                          {}).items()}
    paced = () if triggers else fast

    def take_all() -> int:
        n = 0
        for sub in subs:
            outs = triggers.get(id(sub), ())
            while True:
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, True)
                if got is None:
                    break
                n += 1
                for t in outs:
                    pubs[t].publish(msgs[t][1])
                counts['published'] += len(outs)
        counts['taken'] += n
        return n

    def drain() -> None:
        if drain_s > 0.0:
            while not stop.wait(drain_s):
                take_all()
            return
        # the twin's drain: blocked in an rcl wait set until a message comes
        from contextlib import ExitStack

        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        ws = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, node.context.handle)
        while not stop.is_set():
            if take_all():
                continue
            with ExitStack() as stack:
                ws.clear_entities()
                for sub in subs:
                    stack.enter_context(sub.handle)
                    ws.add_subscription(sub.handle)
                ws.wait(50_000_000)

    threads = [threading.Thread(target=f, daemon=True) for f, need in
               ((publish, paced or ten or one), (drain, reads)) if need]
    for t in threads:
        t.start()
    print('READY', flush=True)      # the bench measures from a while after every READY
    time.sleep(args.seconds)
    stop.set()
    for t in threads:
        t.join(2.0)
    node.destroy_node()
    rclpy.try_shutdown()
    print(json.dumps(dict(role=args.role, **counts)), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
