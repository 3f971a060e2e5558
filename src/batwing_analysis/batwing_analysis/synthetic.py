"""Synthetic current streams and bags written with rosbags, for tests and benchmarks.

A settling limit cycle: currents whose cycle amplitude decays from a transient to a steady
value, plus harmonics and sensor noise, sampled at a fixed rate.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from batwing_analysis.bagio import CURRENT_TOPICS, typestore
from batwing_common.stamps import split_s
from batwing_common.topics import FLAP_COMMAND, full


def settling_currents(duration_s: float, sample_rate_hz: float = 500.0,
                      flap_hz: float = 2.0, lag_s: float = 0.0, gain: float = 1.0,
                      noise_a: float = 0.01, seed: int = 0,
                      t0_s: float = 100.0) -> dict[str, NDArray[np.float64]]:
    """Stamps [s] and upstroke/downstroke currents [A] of a wing settling onto its cycle."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * sample_rate_hz))
    t = t0_s + np.arange(n) / sample_rate_hz
    tl = t - t0_s - lag_s
    envelope = 1.0 + 0.6 * np.exp(-tl.clip(0) / 1.5)
    ph = 2 * np.pi * flap_hz * tl
    up = gain * (0.35 + 0.2 * envelope * np.sin(ph) + 0.02 * np.sin(3 * ph + 0.5))
    down = gain * (0.30 + 0.15 * envelope * np.sin(ph + np.pi) + 0.03 * np.sin(2 * ph))
    up += noise_a * rng.standard_normal(n)
    down += noise_a * rng.standard_normal(n)
    return {'t': t, 'upstroke': up, 'downstroke': down}


def motor_currents_msg(store: Any, t_s: float, seq: int, up: float, down: float,
                       source: str, phase_rad: float = float('nan')) -> Any:
    """A rosbags MotorCurrents message object from ``source`` ("rig" or "twin")."""
    types = store.types
    sec, nanosec = split_s(t_s)
    stamp = types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec)
    header = types['std_msgs/msg/Header'](stamp=stamp, frame_id='')
    return types['batwing_msgs/msg/MotorCurrents'](
        header=header, source=source, seq=seq, device_time_s=t_s, upstroke_raw_a=up,
        downstroke_raw_a=down,
        upstroke_filtered_a=float('nan'), downstroke_filtered_a=float('nan'),
        filter_cutoff_hz=0.0, filter_order=0, motor_duty=0.5, flap_phase_rad=phase_rad)


def write_currents_bag(path: Path, streams: dict[str, dict[str, NDArray[np.float64]]],
                       storage: str = 'mcap', extra: dict[str, list[tuple[int, bytes]]]
                       | None = None, extra_types: dict[str, str] | None = None) -> Path:
    """Write MotorCurrents streams ({"rig": {...}, "twin": {...}}) into a rosbag2 bag (a
    stream's optional "phase" is its flap_phase_rad, NaN without it; optional "seq" its
    sequence numbers, "log_t" its log times [s], the stamps without it).

    ``extra``: more topics as (timestamp ns, CDR bytes), their types in ``extra_types``.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    store = typestore()
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    msgtype = 'batwing_msgs/msg/MotorCurrents'
    with Writer(path, version=9, storage_plugin=plugin) as w:
        for source, s in streams.items():
            conn = w.add_connection(CURRENT_TOPICS[source], msgtype, typestore=store)
            phase = s.get('phase')
            seq = s.get('seq')                  # default: 0, 1, 2, ...
            log_t = s.get('log_t', s['t'])      # the bag's log time [s]; default: the stamp
            for i in range(s['t'].size):
                msg = motor_currents_msg(store, float(s['t'][i]),
                                         i if seq is None else int(seq[i]),
                                         float(s['upstroke'][i]),
                                         float(s['downstroke'][i]), source,
                                         float('nan') if phase is None else float(phase[i]))
                w.write(conn, int(round(log_t[i] * 1e9)), store.serialize_cdr(msg, msgtype))
        for topic, rows in (extra or {}).items():
            conn = w.add_connection(topic, (extra_types or {})[topic], typestore=store)
            for ts, raw in rows:
                w.write(conn, ts, raw)
    return path


def flap_command_rows(rows: Any = ((100.5, 2.0, 0.5),)) -> list[tuple[int, bytes]]:
    """Enabling FlapCommands, one per (stamp [s], frequency [Hz], ramp [s]) of ``rows``, as
    (timestamp ns, CDR bytes) for :func:`write_currents_bag`'s ``extra``."""
    store = typestore()
    ty = store.types
    out = []
    for t, f, ramp in rows:
        ns = int(round(t * 1e9))
        stamp = ty['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9)
        msg = ty['batwing_msgs/msg/FlapCommand'](
            header=ty['std_msgs/msg/Header'](stamp=stamp, frame_id=''), enable=True,
            frequency_hz=f, ramp_s=ramp)
        out.append((ns, store.serialize_cdr(msg, 'batwing_msgs/msg/FlapCommand')))
    return out


def drive_streams(duration_s: float = 2.0) -> dict[str, dict[str, NDArray[np.float64]]]:
    """A rig stream with a crank angle (a drive the twin can follow) and a noiseless twin."""
    rig = settling_currents(duration_s, seed=4)
    rig['phase'] = np.linspace(0.0, 6.0, rig['t'].size)
    return {'rig': rig, 'twin': settling_currents(duration_s, seed=5, noise_a=0.0)}


def write_drive_bag(path: Path, streams: dict[str, dict[str, NDArray[np.float64]]],
                    storage: str = 'mcap', command_topic: str = full(FLAP_COMMAND)) -> Path:
    """:func:`write_currents_bag` with one flap command on ``command_topic`` (what
    batwing-fit and batwing-twin-replay read besides the currents)."""
    return write_currents_bag(path, streams, storage, extra={command_topic: flap_command_rows()},
                              extra_types={command_topic: 'batwing_msgs/msg/FlapCommand'})
