"""One home for the names and small facts every package uses (issue #27 section 2): the topic
names and namespace (batwing_common.topics), the stamp conversion (batwing_common.stamps), the
link-state codes (batwing_common.link_state), the ACS712 gain and offset
(batwing_common.limits) and the setup.py helper share_tree. Each check reads the code, so a new
copy fails here; plain file and import checks, no processes."""

from __future__ import annotations

import ast
from pathlib import Path
import re

import pytest

from batwing_common import limits, topics

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / 'src'
TOPICS_PY = SRC / 'batwing_common' / 'batwing_common' / 'topics.py'
STAMPS_PY = SRC / 'batwing_common' / 'batwing_common' / 'stamps.py'
HERE = Path(__file__).resolve()


def _code_files(tests: bool = True) -> list[Path]:
    """Every Python file of the packages (their launch files too), and with ``tests`` the
    unit tests, process tests and benchmarks."""
    files = [f for f in SRC.glob('*/**/*.py') if '/test/' not in str(f)]
    if tests:
        files += [*SRC.glob('*/test/**/*.py'), *(ROOT / 'tests').glob('*.py'),
                  *(ROOT / 'bench').glob('*.py')]
    return sorted(f for f in set(files) if '/build/' not in str(f))


def _strings(tree: ast.AST) -> list[tuple[int, str]]:
    """(line, text) of the string constants of ``tree`` that are not docstrings (also the
    literal parts of f-strings)."""
    docs = set()
    for node in ast.walk(tree):
        body = getattr(node, 'body', None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr) \
                and isinstance(body[0].value, ast.Constant) \
                and isinstance(body[0].value.value, str):
            docs.add(id(body[0].value))
    return [(n.lineno, n.value) for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs]


def _rel(f: Path) -> str:
    return str(f.relative_to(ROOT))


# ---- topic names -------------------------------------------------------------------------
@pytest.mark.slow
def test_no_code_spells_out_a_full_topic_name() -> None:
    """A full name is ``topics.full(<relative name>)``; the namespace is written once, in
    topics.py (and batwing_testing's copy, checked by test_bringup_launch). Docstrings and
    comments may name topics as a reader sees them."""
    allowed = {TOPICS_PY, ROOT / 'tests' / 'batwing_testing.py',
               SRC / 'batwing_common' / 'test' / 'test_common_topics.py'}   # pins the values
    bad = []
    for f in _code_files():
        if f in allowed:
            continue
        for line, text in _strings(ast.parse(f.read_text(), str(f))):
            if text.startswith(topics.NAMESPACE + '/') or text == topics.NAMESPACE:
                bad.append(f'{_rel(f)}:{line}: {text!r}')
    assert not bad, f'{len(bad)} spelled-out names, e.g. {bad[:20]}'


_CREATE = ('create_publisher', 'create_subscription', 'create_service', 'create_client')


@pytest.mark.slow
def test_every_node_names_its_topics_from_batwing_common_topics() -> None:
    """No literal topic or service name in a create_publisher / create_subscription /
    create_service / create_client call of the packages: each takes batwing_common.topics'
    name (a remap still renames it)."""
    bad = []
    for f in _code_files(tests=False):
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
                    and node.func.attr in _CREATE and len(node.args) > 1 \
                    and isinstance(node.args[1], ast.Constant):
                bad.append(f'{_rel(f)}:{node.lineno}: {node.func.attr} {node.args[1].value!r}')
    assert not bad, bad


def test_the_graph_and_the_tests_take_the_namespace_from_topics() -> None:
    import batwing_testing
    from batwing_bringup import graph
    assert (graph.NAMESPACE, graph.NAMESPACE_ARGS) == (topics.NAMESPACE, topics.NAMESPACE_ARGS)
    assert (batwing_testing.NAMESPACE, batwing_testing.NAMESPACE_ARGS) == \
        (topics.NAMESPACE, topics.NAMESPACE_ARGS)


# ---- stamps ------------------------------------------------------------------------------
_STAMP_COPY = re.compile(r'\.nanosec\s*\*\s*1e-9|1e-9\s*\*\s*[\w.\[\]]*\.nanosec'
                         r'|\.sec\s*\*\s*(?:1_000_000_000|10\s*\*\*\s*9|1e9|1e-9)\b'
                         r'|\bsec\s*\+\s*nanosec\s*\*')


def test_the_stamp_conversion_is_written_once() -> None:
    """``sec + nanosec * 1e-9`` and ``sec * 1_000_000_000 + nanosec`` live in
    batwing_common.stamps; everything else calls it (stamp_s, stamp_ns, seconds, split_s)."""
    bad = [f'{_rel(f)}:{n}: {line.strip()}' for f in _code_files() if f not in (STAMPS_PY, HERE)
           for n, line in enumerate(f.read_text().splitlines(), 1)
           if _STAMP_COPY.search(line.split('#')[0])]
    assert not bad, bad


@pytest.mark.parametrize('line', ['t = st.sec + st.nanosec * 1e-9',
                                  'ns = m.stamp.sec * 1_000_000_000 + m.stamp.nanosec',
                                  'x = s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec'])
def test_the_stamp_check_catches_a_copy(line: str) -> None:
    assert _STAMP_COPY.search(line)


# ---- link states -------------------------------------------------------------------------
_LINK_NUMBER = re.compile(r'link_state\s*[!=]?=\s*[0-3]\b'
                          r'|LINK_(?:UP|DOWN|CONNECTING|TIMEOUT)\s*=\s*\d|\{0: .DOWN.')


@pytest.mark.parametrize('line', ['probe.wait_status(lambda s: s.link_state == 2, 3.0)',
                                  'RigStatus(link_state=0)', 'LINK_UP = 2'])
def test_the_link_check_catches_a_number(line: str) -> None:
    assert _LINK_NUMBER.search(line)


def test_link_states_are_named_not_numbered() -> None:
    """RigStatus.link_state is compared with LinkState (batwing_common.link_state) or the
    message's LINK_* constants, never with a number."""
    home = SRC / 'batwing_common' / 'batwing_common' / 'link_state.py'
    bad = [f'{_rel(f)}:{n}: {line.strip()}' for f in _code_files() if f not in (home, HERE)
           for n, line in enumerate(f.read_text().splitlines(), 1)
           if _LINK_NUMBER.search(line.split('#')[0])]
    assert not bad, bad


# ---- the ACS712 ----------------------------------------------------------------------------
def test_the_current_sensor_gain_and_offset_have_one_home() -> None:
    from batwing_driver.config import PARAMS
    from batwing_fit import record
    from batwing_rig import plant
    import inspect
    spec = {s.name: s.default for s in PARAMS}
    assert spec['current_a_per_count'] == limits.CURRENT_A_PER_COUNT
    assert spec['current_offset_counts'] == limits.CURRENT_OFFSET_COUNTS
    cfg = plant.PlantConfig()
    assert (cfg.a_per_count, cfg.adc_offset_counts) == (limits.CURRENT_A_PER_COUNT,
                                                        limits.CURRENT_OFFSET_COUNTS)
    sim = inspect.signature(record.simulate).parameters
    assert (sim['a_per_count'].default, sim['offset_counts'].default) == \
        (limits.CURRENT_A_PER_COUNT, limits.CURRENT_OFFSET_COUNTS)
    assert limits.CURRENT_A_PER_COUNT == pytest.approx(5.0 / 1024 / 0.185, rel=1e-15)
    home = SRC / 'batwing_common' / 'batwing_common' / 'limits.py'
    bad = [f'{_rel(f)}:{n}: {line.strip()}' for f in _code_files(tests=False) if f != home
           for n, line in enumerate(f.read_text().splitlines(), 1)
           if re.search(r'(?<![\d.])0\.185(?!\d)|/ 1024\.0 /', line.split('#')[0])]
    assert not bad, bad


# ---- share_tree ------------------------------------------------------------------------------
def _share_tree(setup_py: Path) -> str:
    src = setup_py.read_text()
    fns = [n for n in ast.parse(src).body
           if isinstance(n, ast.FunctionDef) and n.name == 'share_tree']
    assert len(fns) == 1, f'{_rel(setup_py)}: {len(fns)} share_tree functions'
    return ast.get_source_segment(src, fns[0]) or ''


def test_every_setup_py_has_the_same_share_tree() -> None:
    """colcon runs each setup.py on its own (a sibling package is not importable while it
    builds, and nothing but setuptools is a build dependency), so the helper is a copy in each;
    the copies are one text, and only SKIP (what a tree leaves out) differs."""
    setups = sorted(p for p in SRC.glob('*/setup.py') if 'share_tree(' in p.read_text())
    assert len(setups) >= 5, setups
    texts = {_rel(p): _share_tree(p) for p in setups}
    first = next(iter(texts.values()))
    assert all(t == first for t in texts.values()), \
        {k: v for k, v in texts.items() if v != first}
    for p in setups:
        assert re.search(r'^SKIP = \(', p.read_text(), re.M), f'{_rel(p)} lacks SKIP'
