"""flap_profile's start waits, in one process over DDS: the first step goes out only once what
it waits for is there (the recorder recording, the driver's samples), and the log says what it
started without when the wait runs out.

Before: a job without the twin started the profile at the rig link's UP, while driver_node was
still inactive (it refused the first step; the rig flapped at the resend a second later), and a
graph started by the launch file could flap before its recorder recorded (the bag missed the
flap's start).
"""

from __future__ import annotations

import pytest

from batwing_testing import assert_throughout, spun_graph, wait_until
from batwing_common.topics import FLAP_COMMAND, MOTOR_CURRENTS, NAMESPACE, full

rclpy = pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

NS = NAMESPACE


@pytest.fixture()
def graph(domain_id):
    """(context, add, commands): nodes added are spun in a thread; the flap commands heard."""
    from rclpy.node import Node

    from batwing_common.qos import COMMANDS
    from batwing_msgs.msg import FlapCommand
    with spun_graph(domain_id) as (ctx, add):
        probe = add(Node('profile_waits_probe', context=ctx))
        commands: list = []
        probe.create_subscription(FlapCommand, full(FLAP_COMMAND), commands.append, COMMANDS)
        yield ctx, add, commands


def _profile(ctx, **params):
    from rclpy.parameter import Parameter

    from batwing_bringup.profile_node import FlapProfileNode
    base = {'t_s': [0.0], 'frequency_hz': [2.0], 'ramp_s': [0.5], 'wait_for_nodes': [''],
            'wait_for_rig_link': False, 'resend_period_s': 0.0, 'wait_timeout_s': 30.0}
    base.update(params)
    return FlapProfileNode(context=ctx, namespace=NS,
                           parameter_overrides=[Parameter(k, value=v) for k, v in base.items()])


@pytest.mark.slow
def test_the_first_step_waits_for_the_recorder_to_record_it(graph):
    """wait_for_recorder: no command while the recorder does not subscribe to flap_command;
    the first step once its drain node does (the recorder's subscriptions are its drain's)."""
    from rclpy.node import Node

    from batwing_common.qos import COMMANDS
    from batwing_msgs.msg import FlapCommand
    ctx, add, commands = graph
    profile = add(_profile(ctx, wait_for_recorder='fake_recorder'))
    wait_until(lambda: profile._pub.get_subscription_count() > 0, 10.0,
               what='the probe subscribed to flap_command')
    assert_throughout(lambda: not commands, 1.0, 'no flap command before the recorder records')
    rec = add(Node('_fake_recorder_drain', namespace=NS, context=ctx))
    rec.create_subscription(FlapCommand, full(FLAP_COMMAND), lambda _m: None, COMMANDS)
    wait_until(lambda: commands, 10.0, what='the first step once the recorder records')
    assert commands[0].enable and commands[0].frequency_hz == pytest.approx(2.0)


@pytest.mark.slow
def test_the_first_step_waits_for_the_drivers_samples(graph):
    """wait_for_rig: a driver that listens but publishes no samples (inactive) gets no command;
    its first sample starts the profile."""
    from rclpy.node import Node

    from batwing_common.qos import COMMANDS, SAMPLES
    from batwing_msgs.msg import FlapCommand, MotorCurrents
    ctx, add, commands = graph
    driver = add(Node('driver_node', namespace=NS, context=ctx))
    driver.create_subscription(FlapCommand, full(FLAP_COMMAND), lambda _m: None, COMMANDS)
    pub = driver.create_publisher(MotorCurrents, full(MOTOR_CURRENTS), SAMPLES)
    profile = add(_profile(ctx, wait_for_nodes=['driver_node']))
    wait_until(lambda: profile._pub.get_subscription_count() >= 2, 10.0,
               what='the driver and the probe subscribed to flap_command')
    assert_throughout(lambda: not commands, 1.0, 'no flap command to an inactive driver')
    wait_until(lambda: pub.get_subscription_count() > 0, 10.0,
               what='the profile subscribed to the samples it waits for')
    pub.publish(MotorCurrents())
    wait_until(lambda: commands, 10.0, what="the first step once the driver's samples come")


@pytest.mark.slow
def test_a_wait_that_runs_out_starts_anyway_and_names_what_was_missing(graph, capfd):
    ctx, add, commands = graph
    add(_profile(ctx, wait_for_recorder='fake_recorder', wait_timeout_s=0.5))
    wait_until(lambda: commands, 10.0, what='the profile started after its timeout')
    err = capfd.readouterr().err
    assert 'without fake_recorder recording' in err and full(FLAP_COMMAND) in err, err
