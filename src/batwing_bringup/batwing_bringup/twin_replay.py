"""batwing-twin-replay BAG [--out DIR]: the measured-drive twin recomputed from a bag.

The bag's rig samples (/batwing/motor_currents, in the bag's order) drive the twin's engine
offline, as fast as the CPU allows, with the sim_node parameters the bag recorded (its
custom_data ``batwing.parameters.sim_node``), else config/sim.yaml's: the output says which.
The twin's topics (/batwing/sim/{joint_states, aero_wrench, tip, motor_currents, wing_state},
the bytes sim_node publishes, stamped with the rig samples' stamps, logged at the rig samples'
log times) go to a new rosbag2 bag ``DIR/bag``, written by the recorder's writer
(:class:`batwing_bringup.recorder.BagWriter`, the input bag's storage), and the figures to
``DIR/replay.json``. DIR defaults to ``<bag>_twin_replay`` next to the bag.

When the bag has a recorded twin the replay is compared with it sample by sample
(batwing_analysis.replay says how samples are paired and where the replay starts): the largest
difference per topic and field, and the samples without a partner on either side. Exit 0 when
every paired sample is equal within ``--tolerance`` in every field and every recorded measured
twin sample has its replayed one (or when there is no recorded twin), 1 with one line when not,
2 with one line on bad input (no bag, a truncated bag, no rig samples with a crank angle).

This command lives in batwing_bringup, not beside the library in batwing_analysis, because
the writer is here and batwing_bringup depends on batwing_analysis (not the other way).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
from typing import Any, Sequence

EXIT_DIFFERENT = 1
EXIT_BAD_INPUT = 2
FLUSH_EVERY = 5000       # samples between flushes of the output bag


def _storage_of(bag: Path) -> str:
    """The output bag's storage: the input's (batwing_analysis.bagio.storage_of), MCAP for a
    bag of neither kind."""
    from batwing_analysis.bagio import storage_of
    return 'sqlite3' if storage_of(bag) == 'sqlite3' else 'mcap'


class BagSink:
    """Writes each replayed sample's messages into a BagWriter."""

    def __init__(self, writer: Any, topics: Sequence[tuple[str, str]]) -> None:
        from batwing_bringup.msgdefs import MessageDefinitions
        from batwing_bringup.recorder import TopicSpec, default_qos_dict
        defs = MessageDefinitions()
        qos = (default_qos_dict('reliable', 'volatile', 1000),)   # batwing_common.qos.SAMPLES
        self.writer = writer
        self.ids = []
        for name, msgtype in topics:
            definition, rihs01 = defs.get(msgtype)
            self.ids.append(writer.add_topic(TopicSpec(name, msgtype, definition, rihs01, qos)))
        self.n = 0

    def __call__(self, log_ns: int, stamp_ns: int, seq: int, payloads: tuple[bytes, ...],
                 sample: Any) -> None:
        for tid, data in zip(self.ids, payloads):
            self.writer.write(tid, log_ns, data, pub_ns=stamp_ns, seq=seq)
        self.n += 1
        if self.n % FLUSH_EVERY == 0:
            self.writer.flush()


def _fmt(x: float) -> str:
    return '0' if x == 0.0 else f'{x:.3g}'


def report_lines(result: Any, tolerance: float) -> list[str]:
    """The comparison's lines (none without a recorded twin)."""
    c = result.comparison
    if c is None:
        return ['no recorded twin in the bag: nothing to compare with']
    lines = [f'comparison with the recorded twin: {c.paired} samples paired; '
             f'{c.recorded_unpaired} recorded measured twin samples without a replayed partner, '
             f'{c.replayed_unpaired} replayed without a recorded partner'
             + (f'; {c.recorded - c.recorded_measured} recorded twin samples of the command '
                f'schedule (no rig sample with their seq and stamp: not replayed)'
                if c.recorded > c.recorded_measured else '')]
    if c.unpaired_runs:
        lines.append('  replayed without a recorded partner, by rig seq: ' + ', '.join(
            f'{a}-{b} ({n})' if n > 1 else f'{a}' for a, b, n in c.unpaired_runs[:8])
            + (f' and {len(c.unpaired_runs) - 8} more runs' if len(c.unpaired_runs) > 8
               else ''))
    for topic, d in c.topics.items():
        f, v = d.largest()
        over = sorted((k for k, x in d.max_abs.items() if x > tolerance),
                      key=lambda k: -d.max_abs[k])
        line = (f'  {topic}: {d.paired} paired, largest difference {_fmt(v)}'
                + (f' ({f})' if v else '') + f' over {len(d.max_abs)} numeric fields')
        if over:
            line += '; above tolerance: ' + ', '.join(f'{k} {_fmt(d.max_abs[k])}'
                                                      for k in over[:8])
        if d.mismatched:
            line += '; unequal: ' + ', '.join(f'{k} in {n}' for k, n in d.mismatched.items())
        lines.append(line)
    return lines


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog='batwing-twin-replay',
        description="Recompute the measured-drive twin from a bag's rig samples (offline), "
                    'write its topics to a new bag and compare it with the recorded twin.')
    ap.add_argument('bag', type=Path, help='bag directory (with metadata.yaml)')
    ap.add_argument('--out', type=Path, default=None,
                    help='output directory: the bag DIR/bag and DIR/replay.json '
                         '(default: <bag>_twin_replay next to the bag)')
    ap.add_argument('--tolerance', type=float, default=1e-9,
                    help='largest difference allowed in any field of a paired sample '
                         '(default 1e-9)')
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from batwing_analysis.errors import AnalysisError
    from batwing_analysis.replay import read_drive, replay_bag
    from batwing_bringup.msgdefs import DefinitionError
    from batwing_bringup.recorder import BagError, BagWriter
    bag = args.bag
    out = args.out or bag.parent / f'{bag.name}_twin_replay'
    writer = None
    try:
        if not (args.tolerance >= 0.0):
            raise AnalysisError(f'--tolerance {args.tolerance!r} must be >= 0')
        drive = read_drive(bag)
        from batwing_analysis.replay import config_of
        cfg, source = config_of(drive)
        writer = BagWriter(out / 'bag', storage=_storage_of(bag)).open()
        writer.update_custom_data({
            'batwing.twin_replay.source_bag': str(Path(bag).resolve()),
            'batwing.twin_replay.parameters': json.dumps(cfg.values, sort_keys=True),
            'batwing.twin_replay.parameters_source': source})
        sink = BagSink(writer, cfg.topics())
        result = replay_bag(drive, args.tolerance, sink)
        writer.close()
        writer = None
    except (AnalysisError, BagError, DefinitionError, OSError) as exc:
        if writer is not None:
            try:
                writer.close()
            except (BagError, OSError):
                pass
        text = ' '.join(str(exc).split()) or type(exc).__name__
        print(f'batwing-twin-replay: error: {text}', file=sys.stderr)
        return EXIT_BAD_INPUT
    values = ', '.join(f'{k} {v!r}' for k, v in cfg.values.items())
    where = ('recorded in the bag' if source == 'recorded'
             else 'not recorded in the bag: sim.yaml defaults')
    print(f'sim_node parameters: {where} ({values})')
    if cfg.drive != 'measured':
        print(f'note: the recorded sim_node ran drive {cfg.drive}: its twin is not the '
              f'measured twin replayed here')
    print(f'start: {result.start_note}')
    print(result.live_line())
    print(result.summary_line() + f'; wrote {out / "bag"}')
    for line in report_lines(result, args.tolerance):
        print(line)
    (out / 'replay.json').write_text(json.dumps(result.as_dict(args.tolerance), indent=1,
                                                default=str))
    c = result.comparison
    if c is None:
        return 0
    if c.equal(args.tolerance):
        print(f'equal: the replay equals the recorded twin within {args.tolerance:g} in every '
              f'field of all {c.paired} paired samples')
        return 0
    topic, fld, value = c.largest()
    why = (f'largest difference {_fmt(value)} in {topic} {fld}' if value > args.tolerance
           else f'{c.recorded_unpaired} recorded measured twin samples without a replayed one'
           if c.recorded_unpaired else 'unequal non-numeric fields' if c.paired
           else 'no sample paired')
    print(f'batwing-twin-replay: the replay differs from the recorded twin: {why} '
          f'(tolerance {args.tolerance:g})', file=sys.stderr)
    return EXIT_DIFFERENT


if __name__ == '__main__':
    raise SystemExit(main())
