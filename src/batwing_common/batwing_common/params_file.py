"""ROS params files (``--params-file``): the section of one node, whatever its key's form.

The installed files key each section ``/**/<node>``: rcl applies it to that node in any
namespace, so the same file serves the graph (every node in ``/batwing``: the launch file,
batwing-run) and a node started by hand without one. A bare ``<node>`` key is read by rcl as
``/<node>`` and so reaches only a node in the root namespace: it no longer applies to the
graph's nodes. Python readers of these files (batwing-run, batwing-analyze, the profile, tests)
find a node's section with :func:`node_parameters`, which takes every form, so that older files
(and the copies recorded in older bags) still read. Plain Python, no ROS.
"""

from __future__ import annotations

import os
from pathlib import Path

from typing import Any, Mapping

from batwing_common.topics import NAMESPACE

#: the key forms of ``node``'s section, in the order they are looked up
KEY_FORMS = ('/**/{node}', '{node}', '/{node}', NAMESPACE + '/{node}')


def section_key(doc: Mapping[str, Any], node: str) -> str | None:
    """The key of ``node``'s section (one with ``ros__parameters``) in ``doc``, or None."""
    for form in KEY_FORMS:
        key = form.format(node=node)
        section = doc.get(key) if isinstance(doc, Mapping) else None
        if isinstance(section, Mapping) and 'ros__parameters' in section:
            return key
    return None


def node_parameters(doc: Mapping[str, Any], node: str) -> dict[str, Any]:
    """``node``'s ``ros__parameters`` in the loaded params file ``doc`` (the dict itself, so a
    caller may change it in place); empty if ``doc`` has no section for ``node``."""
    key = section_key(doc, node)
    if key is None:
        return {}
    params = doc[key]['ros__parameters']
    return params if isinstance(params, dict) else {}


__all__ = ['KEY_FORMS', 'node_parameters', 'section_key']


def installed_config(package: str, name: str, source_dir: Path) -> Path | None:
    """``share/<package>/config/<name>`` under the first AMENT_PREFIX_PATH prefix that has it,
    else ``source_dir/config/<name>`` (the source tree's), else None."""
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        p = Path(prefix) / 'share' / package / 'config' / name
        if prefix and p.is_file():
            return p
    p = source_dir / 'config' / name
    return p if p.is_file() else None
