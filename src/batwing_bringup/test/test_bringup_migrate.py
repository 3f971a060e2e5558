"""batwing_bringup.migrate: a message of an older definition, rewritten in the installed one."""

from __future__ import annotations

import math

import numpy as np

from batwing_analysis.bagio import typestore
from batwing_bringup.migrate import convert, default_message, definitions_differ, migrator

OLD_MOTOR_CURRENTS = """std_msgs/Header header
uint32 seq
float64 device_time_s
float64 upstroke_raw_a
float64 downstroke_raw_a
float64 upstroke_filtered_a
float64 downstroke_filtered_a
float32 filter_cutoff_hz
uint8 filter_order
float32 motor_duty
float64 flap_phase_rad
"""
MC = 'batwing_msgs/msg/MotorCurrents'


def _old_store():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(OLD_MOTOR_CURRENTS, MC))
    return store


def _old_sample(store, frame_id='twin'):
    t = store.types
    header = t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](sec=7, nanosec=9),
                                      frame_id=frame_id)
    return t[MC](header=header, seq=41, device_time_s=1.5, upstroke_raw_a=0.25,
                 downstroke_raw_a=-0.5, upstroke_filtered_a=0.2, downstroke_filtered_a=-0.4,
                 filter_cutoff_hz=20.0, filter_order=4, motor_duty=0.75, flap_phase_rad=math.nan)


def test_an_old_motor_currents_gets_its_source_from_frame_id_and_keeps_every_value() -> None:
    old_store, new_store = _old_store(), typestore()
    assert definitions_differ(old_store, new_store, MC)
    run = migrator(old_store, new_store, MC)
    raw = bytes(old_store.serialize_cdr(_old_sample(old_store), MC))
    new = new_store.deserialize_cdr(run(raw), MC)
    assert (new.source, new.header.frame_id) == ('twin', '')
    assert (new.header.stamp.sec, new.header.stamp.nanosec, new.seq) == (7, 9, 41)
    assert (new.upstroke_raw_a, new.downstroke_raw_a, new.filter_order, new.motor_duty) == \
        (0.25, -0.5, 4, 0.75)
    assert math.isnan(new.flap_phase_rad)
    # and it decodes with rclpy's installed class too, as a live subscriber would
    from rclpy.serialization import deserialize_message

    from batwing_msgs.msg import MotorCurrents
    live = deserialize_message(run(raw), MotorCurrents)
    assert (live.source, live.seq, live.upstroke_raw_a) == ('twin', 41, 0.25)


def test_agreeing_definitions_are_not_touched() -> None:
    store = typestore()
    assert not definitions_differ(store, typestore(), MC)
    assert migrator(store, typestore(), MC) is None
    assert migrator(store, typestore(), 'batwing_msgs/msg/Nope') is None


def test_new_fields_get_defaults_of_their_kind() -> None:
    store = typestore()
    rm = default_message(store, 'batwing_msgs/msg/ReturnMap')
    assert rm.signal == '' and rm.peak_count == 0 and rm.settled is False
    assert isinstance(rm.peak_values, np.ndarray) and rm.peak_values.size == 0
    assert rm.peak_times == [] and rm.header.stamp.sec == 0
    again = convert(rm, store, 'batwing_msgs/msg/ReturnMap')
    assert again.signal == '' and again.peak_values.size == 0
