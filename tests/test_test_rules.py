"""CONTRIBUTING's test rules, held over every test file (plain AST reading, no node started).

- No test sleeps its way to green: a wait on a condition is ``batwing_testing.wait_until``
  (which names the condition); time that passes on purpose is ``hold`` (a recording, a fault's
  length), ``assert_throughout`` (a condition over a window) or ``Pacer`` (a source's rate).
  Only batwing_testing.py calls ``time.sleep``. Code a test runs in a child process (a string
  passed to ``python -c``) is that child's, not the test's, and is not read here.
- A unit test (``src/<pkg>/test/``) runs none of our executables and starts no node, no
  simavr and no cluster; a file that must start a process of its own (a fresh interpreter to
  pin a process-wide behaviour, the compiled host build of the firmware's codec) says so
  with the ``process`` marker, and each such file is listed here with its reason.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from batwing_testing import ROOT

TEST_FILES = sorted(
    [p for p in (ROOT / 'tests').rglob('*.py') if 'node_modules' not in p.parts]
    + list((ROOT / 'src').glob('*/test/**/*.py')))


def _sleep_calls(path: Path) -> list[int]:
    """Lines of ``time.sleep(...)`` calls, and of ``sleep(...)`` where ``from time import
    sleep`` brought it in."""
    tree = ast.parse(path.read_text(), str(path))
    bare = any(isinstance(n, ast.ImportFrom) and n.module == 'time'
               and any(a.name == 'sleep' for a in n.names) for n in ast.walk(tree))
    lines = []
    for n in ast.walk(tree):
        if not isinstance(n, ast.Call):
            continue
        f = n.func
        if (isinstance(f, ast.Attribute) and f.attr == 'sleep' and isinstance(f.value, ast.Name)
                and f.value.id == 'time') or (bare and isinstance(f, ast.Name)
                                               and f.id == 'sleep'):
            lines.append(n.lineno)
    return lines


def test_the_rule_reader_finds_a_sleep(tmp_path):
    p = tmp_path / 'x.py'
    p.write_text('import time\nfrom time import sleep\n\n\ndef f():\n    time.sleep(1)\n'
                 '    sleep(2)\n    code = "time.sleep(3)"\n')
    assert _sleep_calls(p) == [6, 7]


@pytest.mark.slow
def test_no_test_calls_time_sleep():
    assert len(TEST_FILES) > 50, TEST_FILES      # the glob found the suite
    found = {str(p.relative_to(ROOT)): lines for p in TEST_FILES
             if p.name != 'batwing_testing.py' and (lines := _sleep_calls(p))}
    assert not found, ('time.sleep in a test (use wait_until on a named condition, or hold / '
                       f'assert_throughout / Pacer for time that passes on purpose): {found}')


UNIT_TESTS = sorted((ROOT / 'src').glob('*/test/**/test_*.py'))
#: what starts a process
_PROCESS_CALLS = {('subprocess', 'run'), ('subprocess', 'Popen'), ('subprocess', 'check_call'),
                  ('subprocess', 'check_output'), ('subprocess', 'call'), ('os', 'fork'),
                  ('pty', 'fork'), ('multiprocessing', 'Process')}


def _starts_processes(tree: ast.AST) -> bool:
    return any(isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)
               and isinstance(n.func.value, ast.Name)
               and (n.func.value.id, n.func.attr) in _PROCESS_CALLS for n in ast.walk(tree))


def _marks(tree: ast.Module) -> set[str]:
    """The marker names of the module's ``pytestmark``."""
    for n in tree.body:
        if isinstance(n, ast.Assign) and any(isinstance(t, ast.Name) and t.id == 'pytestmark'
                                             for t in n.targets):
            return {a.attr for a in ast.walk(n.value) if isinstance(a, ast.Attribute)
                    and isinstance(a.value, ast.Attribute) and a.value.attr == 'mark'}
    return set()


def _runs_our_executable(tree: ast.AST) -> bool:
    """A literal ``'-m', 'batwing_...'`` pair, or a call of batwing_testing's executable(),
    start_node or NodeProcess."""
    for n in ast.walk(tree):
        if isinstance(n, (ast.List, ast.Tuple)):
            vals = [e.value if isinstance(e, ast.Constant) else None for e in n.elts]
            if any(a == '-m' and isinstance(b, str) and b.startswith('batwing')
                   for a, b in zip(vals, vals[1:])):
                return True
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and \
                n.func.id in ('executable', 'start_node', 'NodeProcess'):
            return True
    return False


def test_the_process_readers_see_what_they_look_for():
    tree = ast.parse('import pytest, subprocess\npytestmark = [pytest.mark.process]\n'
                     "subprocess.run([sys.executable, '-m', 'batwing_fit.cli'])\n")
    assert _starts_processes(tree) and _marks(tree) == {'process'}
    assert _runs_our_executable(tree)
    assert not _runs_our_executable(ast.parse("subprocess.run(['avr-nm', '-C', elf])"))


@pytest.mark.slow
def test_unit_tests_start_no_node_and_no_executable_of_ours():
    """CONTRIBUTING: a test that starts a node or runs one of our executables is a process
    test and lives in tests/; a unit test file with a child process of its own carries the
    ``process`` marker (``pytest -m "not process"`` leaves them out)."""
    assert len(UNIT_TESTS) > 30, UNIT_TESTS
    ours, unmarked = [], []
    for path in UNIT_TESTS:
        tree = ast.parse(path.read_text(), str(path))
        name = str(path.relative_to(ROOT))
        if _runs_our_executable(tree):
            ours.append(name)
        if _starts_processes(tree) and 'process' not in _marks(tree):
            unmarked.append(name)
    assert not ours, f'unit tests running a node or an executable of ours (to tests/): {ours}'
    assert not unmarked, f'unit tests starting a process without the process marker: {unmarked}'


@pytest.mark.parametrize('seconds,why', [(-1.0, 'x'), (float('nan'), 'x'), (1.0, '')])
def test_hold_wants_a_duration_and_a_reason(seconds, why):
    from batwing_testing import hold
    with pytest.raises(ValueError):
        hold(seconds, why)


def test_assert_throughout_fails_when_the_condition_breaks():
    from batwing_testing import assert_throughout
    calls = iter([True, True, False])
    with pytest.raises(AssertionError, match='the thing'):
        assert_throughout(lambda: next(calls), 5.0, 'the thing', interval_s=0.001)


def test_pacer_keeps_its_schedule():
    import time

    from batwing_testing import Pacer
    pace = Pacer(1000.0)
    t0 = pace.t0
    for _ in range(20):
        pace.tick()
    assert time.monotonic() - t0 >= 20 / 1000.0


def test_parallel_workers_get_disjoint_domain_slices():
    from batwing_testing import DOMAIN_BASE, DOMAIN_SPAN, _worker_slice
    assert _worker_slice({}) == (DOMAIN_BASE, DOMAIN_SPAN)
    slices = [_worker_slice({'PYTEST_XDIST_WORKER': f'gw{k}', 'PYTEST_XDIST_WORKER_COUNT': '3'})
              for k in range(3)]
    domains = [set(range(a, a + n)) for a, n in slices]
    assert all(domains) and not (domains[0] & domains[1] or domains[1] & domains[2]
                                 or domains[0] & domains[2])
    assert max(max(d) for d in domains) < DOMAIN_BASE + DOMAIN_SPAN
