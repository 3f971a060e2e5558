"""The list of every node's logging call sites (tests/log_sites.py), ROS-free, and the rule
that holds it (issue #24 §2: each logging call site of each node is exercised once by a test).

- each module with a site has a ``tests/test_log_sites_*.py`` that runs its node(s) and asserts
  that every site of the module was reached (:data:`COVERED_BY`); a new module with a site and
  no such test fails here, a new site in a covered module fails that module's test;
- a site reached by another test instead (``ELSEWHERE`` of a ``test_log_sites_*`` module)
  names a test that exists and asserts the site's words;
- no call site chooses its severity at run time: rclpy refuses a second severity at one call
  site (``Logger severity cannot be changed between calls``), the failure that killed
  sim_node's publisher thread.
"""

from __future__ import annotations

import ast
from pathlib import Path

import log_sites
import pytest

TESTS = Path(__file__).resolve().parent

#: each module with logging sites -> the test module that reaches every one of them
COVERED_BY = {
    'batwing_analysis/batwing_analysis/node.py': 'test_log_sites_analysis.py',
    'batwing_common/batwing_common/params.py': 'test_log_sites_analysis.py',
    'batwing_sim/batwing_sim/tf_node.py': 'test_log_sites_analysis.py',
    'batwing_bringup/batwing_bringup/player_node.py': 'test_log_sites_bringup.py',
    'batwing_bringup/batwing_bringup/profile_node.py': 'test_log_sites_bringup.py',
    'batwing_bringup/batwing_bringup/recorder_node.py': 'test_log_sites_bringup.py',
    'batwing_bringup/batwing_bringup/recorder_meta.py': 'test_log_sites_bringup.py',
    'batwing_bringup/batwing_bringup/foxglove_node.py': 'test_log_sites_bringup.py',
    'batwing_sim/batwing_sim/node.py': 'test_log_sites_sim.py',
    'batwing_driver/batwing_driver/node.py': 'test_log_sites_driver.py',
}


def _module_constant(path: Path, name: str) -> object:
    """A module-level constant of a test module, read, not imported: its literal value, in
    which the names of earlier string constants of the module (``DRIVER = '...'``) count."""
    known: dict[str, object] = {}
    for node in ast.parse(path.read_text()).body:
        targets = (node.targets if isinstance(node, ast.Assign) else
                   [node.target] if isinstance(node, ast.AnnAssign) and node.value else [])
        for t in targets:
            if not isinstance(t, ast.Name):
                continue
            try:
                value = eval(compile(ast.Expression(node.value), str(path), 'eval'),  # noqa: S307
                             {'__builtins__': {}}, dict(known))
            except Exception:  # noqa: BLE001 - not a constant of literals and known names
                continue
            known[t.id] = value
    return known.get(name)


def test_the_finder_sees_every_kind_of_call_site(tmp_path):
    pkg = tmp_path / 'pkg' / 'pkg'
    pkg.mkdir(parents=True)
    (pkg / 'node.py').write_text(
        'class N:\n'
        '    def a(self):\n'
        "        self.get_logger().info(f'up at {1} Hz')\n"
        '    def b(self, x):\n'
        '        log = self.get_logger()\n'
        "        log.warning('lost ' + x, throttle_duration_sec=1.0)\n"
        '    def c(self, bad):\n'
        '        (self.get_logger().error if bad else self.get_logger().info)(\n'
        "            'chosen')\n"
        '    def d(self, other):\n'
        "        other.warning('not a node logger')\n"
        "        self._node.get_logger().fatal(message='gone')\n")
    (tmp_path / 'pkg' / 'test').mkdir()
    (tmp_path / 'pkg' / 'test' / 'test_x.py').write_text("x.get_logger().info('t')\n")
    assert log_sites.node_files(tmp_path) == [pkg / 'node.py']
    got = [(s.function, s.severities, s.prefix, s.throttled, s.line, s.end_line)
           for s in log_sites.sites(pkg / 'node.py', tmp_path)]
    assert got == [('N.a', ('INFO',), 'up at ', False, 3, 3),
                   ('N.b', ('WARN',), 'lost ', True, 6, 6),
                   ('N.c', ('ERROR', 'INFO'), 'chosen', False, 8, 9),
                   ('N.d', ('FATAL',), 'gone', False, 12, 12)]


def test_log_lines_are_read_back_to_their_sites(tmp_path, tmp_path_factory):
    pkg = tmp_path / 'pkg' / 'pkg'
    pkg.mkdir(parents=True)
    node = pkg / 'node.py'
    node.write_text('class N:\n'
                    '    def a(self):\n'
                    '        self.get_logger().info(\n'
                    "            f'up at {1} Hz')\n"
                    "        self.get_logger().error('down')\n")
    out = (f'noise\n[INFO] [batwing.n] @{node}:3 a: up at 1 Hz\n'
           f'[WARN] [batwing.n] @{node}:5 a: down\n')     # a WARN is not the ERROR site
    seen = log_sites.reached([out], tmp_path)
    assert [(ln.path, ln.line, ln.severity) for ln in seen] == [
        ('pkg/pkg/node.py', 3, 'INFO'), ('pkg/pkg/node.py', 5, 'WARN')]
    copy = tmp_path_factory.mktemp('install') / 'site-packages' / 'pkg' / 'node.py'  # a copy
    copy.parent.mkdir(parents=True)
    copy.write_text(node.read_text())
    assert log_sites.reached([f'[INFO] [n] @{copy}:3 a: up'], tmp_path)[0].path == \
        'pkg/pkg/node.py'
    missing = log_sites.unreached(['pkg/pkg/node.py'], seen, tmp_path)
    assert len(missing) == 1 and "'down'" in missing[0] and '[ERROR]' in missing[0]
    assert log_sites.unreached(['pkg/pkg/node.py'], seen, tmp_path,
                               elsewhere={('pkg/pkg/node.py', 'N.a', 'ERROR'): 't'}) == []


def test_no_call_site_chooses_its_severity_at_run_time():
    chosen = [str(s) for ss in log_sites.all_sites().values() for s in ss
              if len(s.severities) > 1]
    assert not chosen, ('one rclpy call site per severity (a second raises "Logger severity '
                        'cannot be changed between calls"): ' + '; '.join(chosen))


@pytest.mark.slow
def test_every_module_with_a_logging_site_has_a_test_that_reaches_them_all():
    found = {p for p, ss in log_sites.all_sites().items() if ss}
    assert found <= set(COVERED_BY), f'no log-site test for {sorted(found - set(COVERED_BY))}'
    for rel, test in COVERED_BY.items():
        path = TESTS / test
        assert path.exists(), f'{test} (for {rel}) is missing'
        covered = _module_constant(path, 'COVERS') or ()
        assert rel in covered, f'{test} COVERS does not list {rel}'
        assert 'assert_reached(' in path.read_text(), f'{test} never calls assert_reached'


def _test_source(test_id: str) -> str:
    file, _, name = test_id.partition('::')
    path = TESTS.parent / file
    assert path.exists(), f'{test_id}: no {file}'
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and node.name == name:
            return ast.get_source_segment(path.read_text(), node) or ''
    raise AssertionError(f'{test_id}: no test {name} in {file}')


@pytest.mark.parametrize('test', sorted(set(COVERED_BY.values())))
def test_a_site_reached_elsewhere_names_a_test_that_asserts_its_words(test):
    """``ELSEWHERE = {(path, function, severity): (test id, words)}``: the site is one of the
    module's, the test exists, and its source holds the words (a regular expression the line
    is asserted with), which the site's literal prefix starts or the site builds."""
    elsewhere = _module_constant(TESTS / test, 'ELSEWHERE') or {}
    every = log_sites.all_sites()
    for (rel, function, severity), (test_id, words) in elsewhere.items():
        ours = [s for s in every.get(rel, []) if s.function == function
                and severity in s.severities]
        assert ours, f'{test}: ELSEWHERE names no site {rel} {function} {severity}'
        body = _test_source(test_id)
        assert words in body, f'{test_id} does not assert {words!r}'
        for s in ours:      # a literal start: the words are that start's
            start = s.prefix[:12] if s.prefix else ''
            assert words.startswith(start), f'{test_id}: {words!r} is not the words of {s}'
