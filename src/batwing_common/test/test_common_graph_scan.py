"""new_topics: the graph's topics not yet subscribed, from a plain graph (no ROS)."""

from __future__ import annotations

from types import SimpleNamespace

from batwing_common.graph_scan import NewTopic, new_topics, scan_node
from batwing_common.topics import MOTOR_CURRENTS, NAMESPACE, RIG_STATUS, full


def _pub(node: str, qos: str = 'q') -> SimpleNamespace:
    return SimpleNamespace(node_name=node, qos_profile=qos)


GRAPH = [(full(MOTOR_CURRENTS), ['batwing_msgs/msg/MotorCurrents']),
         (full(RIG_STATUS), ['batwing_msgs/msg/RigStatus']),
         ('/rosout', ['rcl_interfaces/msg/Log']),
         (full('only_drain'), ['std_msgs/msg/String']),
         (full('nobody'), ['std_msgs/msg/String']),
         (full('two'), ['std_msgs/msg/String', 'std_msgs/msg/UInt32'])]
PUBS = {full(MOTOR_CURRENTS): [_pub('driver_node', 'reliable'), _pub('_rec_drain')],
        full(RIG_STATUS): [_pub('driver_node')], '/rosout': [_pub('x')],
        full('only_drain'): [_pub('_rec_drain')], full('nobody'): [],
        full('two'): [_pub('a'), _pub('b')]}


def _scan(known=(), exclude=('_rec_drain',)):
    asked: list[str] = []

    def publishers_of(name):
        asked.append(name)
        return PUBS[name]
    found = new_topics(GRAPH, publishers_of, lambda n: n.startswith(NAMESPACE + '/'), known,
                       exclude)
    return found, asked


def test_wanted_published_topics_come_with_their_publishers_less_the_excluded_nodes():
    found, asked = _scan()
    assert [t.name for t in found] == [full(MOTOR_CURRENTS), full(RIG_STATUS),
                                       full('two')]
    assert [p.node_name for p in found[0].publishers] == ['driver_node']
    assert found[0].msgtype == 'batwing_msgs/msg/MotorCurrents'
    assert found[2].types == ('std_msgs/msg/String', 'std_msgs/msg/UInt32')
    assert '/rosout' not in asked          # not wanted: its publishers never asked


def test_known_topics_are_skipped_and_a_topic_without_publishers_waits_for_the_next_scan():
    found, asked = _scan(known={full(MOTOR_CURRENTS), full('two')})
    assert [t.name for t in found] == [full(RIG_STATUS)]
    assert full(MOTOR_CURRENTS) not in asked and full('nobody') in asked
    found, _ = _scan(exclude=())
    assert full('only_drain') in [t.name for t in found]


def test_scan_node_asks_the_node_for_the_graph():
    node = SimpleNamespace(get_topic_names_and_types=lambda: GRAPH,
                           get_publishers_info_by_topic=lambda name: PUBS[name])
    assert scan_node(node, lambda n: n == full(RIG_STATUS)) == [
        NewTopic(full(RIG_STATUS), ('batwing_msgs/msg/RigStatus',),
                 tuple(PUBS[full(RIG_STATUS)]))]
