"""The shipped viewer layouts (share/batwing_bringup/layouts): their message paths, checked
against the message definitions, and a preview of the Foxglove layout's panels drawn from a bag.

``batwing-layout-preview BAG --out PNG [--layout FILE]`` draws each panel of the Foxglove layout
(``batwing.foxglove.json``) from the bag with matplotlib, in the layout's order: a Plot panel's
series over time (or, for ``currentCustom``, its y path against its x path from the last message
that has them: the return maps), the 3D panel as the hand tip's path (the apps themselves cannot
run here). Paths are Foxglove message paths, ``/topic{field=="value"}.field.sub[i]``; PlotJuggler
names the same series ``/topic/field/sub[i]``.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import json
import math
from pathlib import Path
import re
import sys
from typing import Any, Iterable, Sequence
import xml.etree.ElementTree as ET

from batwing_common import topics as names
from batwing_common.figures import save_figure

LAYOUTS = ('batwing.foxglove.json', 'batwing.plotjuggler.xml')
TIP_TOPIC = names.full(names.SIM_TIP)     # the 3D panel's stand-in: the tip's path
_FILTER = re.compile(r'\{([A-Za-z_][A-Za-z0-9_]*)==(?:"([^"]*)"|([-0-9.eE+]+))\}')


class LayoutError(ValueError):
    """A layout file that cannot be read, or a path that names no field."""


@dataclass(frozen=True)
class MessagePath:
    topic: str
    fields: tuple[str, ...]               # field names; an int index is "[i]"
    filters: tuple[tuple[str, str], ...]  # (field, value) the message must have

    def __str__(self) -> str:
        return self.topic + ''.join(f'{{{k}=="{v}"}}' for k, v in self.filters) + \
            ''.join(f if f.startswith('[') else f'.{f}' for f in self.fields)


def parse_foxglove_path(text: str, topics: Iterable[str] = ()) -> MessagePath:
    """``/a/b{sig=="x"}.f.g[2]`` -> MessagePath('/a/b', ('f', 'g', '[2]'), (('sig', 'x'),))."""
    filters = tuple((m.group(1), m.group(2) if m.group(2) is not None else m.group(3))
                    for m in _FILTER.finditer(text))
    plain = _FILTER.sub('', text)
    topic, _, rest = plain.partition('.')
    fields: list[str] = []
    for part in [p for p in rest.split('.') if p] if rest else []:
        name, *idx = re.split(r'(?=\[)', part)
        fields += [name, *idx] if name else idx
    if not topic.startswith('/'):
        raise LayoutError(f'{text!r}: a message path starts with a topic (/...)')
    return MessagePath(topic, tuple(fields), filters)


def parse_plotjuggler_series(text: str, topics: Sequence[str]) -> MessagePath:
    """``/batwing/sim/tip/point/y`` -> the longest known topic that prefixes it, then fields."""
    for topic in sorted(topics, key=len, reverse=True):
        if text.startswith(topic + '/'):
            rest = text[len(topic) + 1:]
            fields: list[str] = []
            for part in rest.split('/'):
                name, *idx = re.split(r'(?=\[)', part)
                fields += [name, *idx]
            return MessagePath(topic, tuple(fields), ())
    raise LayoutError(f'{text!r}: no known topic is a prefix of it')


def foxglove_paths(doc: dict) -> list[tuple[str, str]]:
    """(panel id, path text) of every message path and topic a Foxglove layout names."""
    out = []
    for pid, cfg in doc.get('configById', {}).items():
        for p in cfg.get('paths', []):
            out.append((pid, p['value']))
        if 'xAxisPath' in cfg:
            out.append((pid, cfg['xAxisPath']['value']))
        if 'topicPath' in cfg:
            out.append((pid, cfg['topicPath']))
        for layer in cfg.get('layers', {}).values():
            if layer.get('sourceType') == 'topic':
                out.append((pid, layer['topic']))
        for topic in cfg.get('topics', {}):
            out.append((pid, topic))
    return out


def plotjuggler_series(root: ET.Element) -> tuple[list[str], list[str]]:
    """(series names of the curves, topics the streamer subscribes to) of a PlotJuggler layout."""
    series = []
    for curve in root.iter('curve'):
        if curve.get('curve_x'):
            series += [curve.get('curve_x'), curve.get('curve_y')]
        else:
            series.append(curve.get('name'))
    topics = [t.get('name') for t in root.iter('topic')]
    return [s for s in series if s], [t for t in topics if t]


def load_layout(path: Path) -> Any:
    try:
        text = path.read_text(encoding='utf-8')
        return json.loads(text) if path.suffix == '.json' else ET.fromstring(text)
    except (OSError, ValueError, ET.ParseError) as exc:
        raise LayoutError(f'{path}: not a readable layout ({exc})') from None


# --- field resolution against the .msg definitions ------------------------------------------
def _fields(defs: Any, msgtype: str) -> dict[str, str]:
    """name -> type (with array suffix) of ``msgtype``'s fields, from its .msg text."""
    from batwing_bringup.msgdefs import normalize_type
    out = {}
    for raw in defs.msg_text(normalize_type(msgtype)).splitlines():
        parts = raw.split('#', 1)[0].split()
        if len(parts) >= 2 and '=' not in raw.split('#', 1)[0]:   # not a constant
            out[parts[1]] = parts[0]
    return out


def resolve(defs: Any, msgtype: str, path: MessagePath) -> str:
    """The type at the end of ``path`` in ``msgtype`` (LayoutError naming what is missing)."""
    from batwing_bringup.msgdefs import BUILTIN_TYPES
    pkg = msgtype.split('/')[0]
    typ = msgtype
    for key, _ in path.filters:
        if key not in _fields(defs, msgtype):
            raise LayoutError(f'{path}: {msgtype} has no field {key!r} to filter on')
    for f in path.fields:
        if f.startswith('['):
            if not typ.endswith(']'):
                raise LayoutError(f'{path}: {typ} is not an array')
            typ = re.sub(r'\[[0-9<=]*\]$', '', typ)
            continue
        base = re.sub(r'\[[0-9<=]*\]$', '', typ)
        if base in BUILTIN_TYPES or typ.endswith(']'):
            raise LayoutError(f'{path}: {typ} has no field {f!r}')
        fields = _fields(defs, base if '/' in base else f'{pkg}/{base}')
        if f not in fields:
            raise LayoutError(f'{path}: {base} has no field {f!r} (fields: {sorted(fields)})')
        typ = fields[f]
        if typ == 'Header':
            typ = 'std_msgs/Header'
        elif '/' not in re.sub(r'\[.*$', '', typ) and re.sub(r'\[.*$', '', typ) \
                not in BUILTIN_TYPES:
            typ = f'{base.split("/")[0]}/{typ}'
        pkg = typ.split('/')[0] if '/' in typ else pkg
    return typ


# --- preview ------------------------------------------------------------------------------
def _value(msg: Any, fields: Sequence[str]) -> Any:
    for f in fields:
        msg = msg[int(f[1:-1])] if f.startswith('[') else getattr(msg, f)
    return msg


def _messages(bag: Path, topics: set[str]) -> dict[str, list[tuple[float, Any]]]:
    from batwing_analysis.bagio import BagFile
    out: dict[str, list[tuple[float, Any]]] = {t: [] for t in topics}
    with BagFile(bag) as reader:          # the bag's own definitions first
        for topic, t_ns, _, msg in reader.messages(topics):
            out[topic].append((t_ns * 1e-9, msg))
    return out


def _leaves(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _leaves(node['first']) + _leaves(node['second'])


def render_preview(layout: dict, bag: Path, out: Path) -> list[str]:
    """Draw the layout's panels from ``bag`` into ``out`` (PNG); the panel ids drawn."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    panels = [p for p in _leaves(layout['layout']) if p.split('!')[0] in ('Plot', '3D')]
    cfgs = layout['configById']
    parsed = {pid: [parse_foxglove_path(t) for _, t in foxglove_paths({'configById': {
        pid: cfgs[pid]}})] for pid in panels}
    topics = {p.topic for paths in parsed.values() for p in paths} | {TIP_TOPIC}
    data = _messages(bag, topics)
    t0 = min((rows[0][0] for rows in data.values() if rows), default=0.0)
    cols = 3
    fig, axes = plt.subplots(math.ceil(len(panels) / cols), cols, figsize=(15, 4.2 * math.ceil(
        len(panels) / cols)), squeeze=False)
    for ax, pid in zip(axes.flat, panels):
        cfg = cfgs[pid]
        ax.set_title(cfg.get('title', pid), fontsize=9)
        if pid.startswith('3D'):
            tip = data.get(TIP_TOPIC, [])
            ax.plot([m.point.y for _, m in tip], [m.point.z for _, m in tip], lw=0.6)
            ax.set(title="3D: the twin's wing (here its tip's path, y-z) [m]", aspect='equal')
            continue
        ys = [parse_foxglove_path(p['value']) for p in cfg['paths']]
        if cfg.get('xAxisVal') == 'currentCustom':
            xp = parse_foxglove_path(cfg['xAxisPath']['value'])
            for yp in ys:
                rows = [m for _, m in data[yp.topic] if all(
                    str(getattr(m, k)) == v for k, v in yp.filters)]
                if rows:
                    last = rows[-1]
                    ax.plot(_value(last, xp.fields), _value(last, yp.fields), 'o', ms=3)
            lims = ax.get_xlim()
            ax.plot(lims, lims, 'k:', lw=0.6)
            ax.set(xlabel='peak n', ylabel='peak n+1')
            continue
        for yp in ys:
            rows = [(t, m) for t, m in data[yp.topic] if all(
                str(getattr(m, k)) == v for k, v in yp.filters)]
            ax.plot([t - t0 for t, _ in rows], [float(_value(m, yp.fields)) for _, m in rows],
                    lw=0.6, label=str(yp).removeprefix(names.NAMESPACE + '/'))
        missing = sorted({yp.topic for yp in ys if not data[yp.topic]})
        if missing:
            ax.text(0.5, 0.5, 'not in this bag:\n' + '\n'.join(missing), ha='center',
                    va='center', transform=ax.transAxes, fontsize=8, color='grey')
        ax.set_xlabel('receive time [s]')
        ax.legend(fontsize=7, loc='upper left')
    for ax in list(axes.flat)[len(panels):]:
        ax.axis('off')
    fig.suptitle(f'Panels of {LAYOUTS[0]} drawn from {bag.name}', fontsize=11)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, out, dpi=80)
    return panels


def installed_layout(name: str) -> Path:
    from batwing_bringup.graph import find_share
    share = find_share('batwing_bringup')
    if share is None:
        raise LayoutError('batwing_bringup is not installed (source scripts/env.sh)')
    return share / 'layouts' / name


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='batwing-layout-preview', description=__doc__.split(
        '\n\n')[1].split('``')[0].strip() or None)
    ap.add_argument('bag', type=Path)
    ap.add_argument('--out', type=Path, required=True, help='PNG to write')
    ap.add_argument('--layout', type=Path, default=None,
                    help=f'Foxglove layout (default: the installed {LAYOUTS[0]})')
    a = ap.parse_args(argv)
    try:
        layout = load_layout(a.layout or installed_layout(LAYOUTS[0]))
        if not (a.bag / 'metadata.yaml').is_file():
            raise LayoutError(f'{a.bag}: not a rosbag2 bag (no metadata.yaml)')
        panels = render_preview(layout, a.bag, a.out)
    except (LayoutError, OSError) as exc:
        print(f'batwing-layout-preview: {exc}', file=sys.stderr)
        return 1
    print(f'{a.out}: {len(panels)} panels')
    return 0
