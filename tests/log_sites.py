"""Every logging call site of every node, found in the source (ROS-free), and the sites a node
process's output shows were reached (issue #24: each one is exercised by a test).

A *site* is one rclpy logger call in the source of a node: ``self.get_logger().info(...)``,
``log.warning(...)`` after ``log = self.get_logger()``, ``self._node.get_logger().error(...)``
in a node's helper module, and so on: every call whose callee is a severity method
(:data:`SEVERITIES`) of a ``get_logger()`` value. rclpy keeps one context per call site (the
caller's function, file, line and bytecode offset) and refuses a second severity there
(``ValueError: Logger severity cannot be changed between calls``, which killed sim_node's
publisher thread, issue #24), so a callee that chooses its severity at run time,
``(log.warning if refused else log.info)(message)``, is found too: :attr:`Site.severities` then
has both, and ``tests/test_log_sites.py`` refuses it.

:func:`node_files` lists the modules with such sites (every ``*.py`` under ``src/<pkg>/<pkg>/``
that calls ``get_logger()``); :func:`sites` parses one (:mod:`ast`, nothing imported).

A node process started with :func:`site_env` prints each log line with its call site (rclpy's
``RCUTILS_CONSOLE_OUTPUT_FORMAT``: file, line, function); :func:`reached` reads them back from
the output and :func:`unreached` names the sites of a file that no line came from. Each
``tests/test_log_sites_<node>.py`` runs its node through its paths and asserts that nothing of
its files is unreached: a site added to a node without a test that reaches it fails there.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
import os
from pathlib import Path
import re
from typing import Callable, Iterable, Mapping

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / 'src'

#: rclpy's logger methods, by the severity name its console output prints
SEVERITIES = {'debug': 'DEBUG', 'info': 'INFO', 'warn': 'WARN', 'warning': 'WARN',
              'error': 'ERROR', 'fatal': 'FATAL'}

#: a log line printed with its site: ``[WARN] [batwing.sim_node] @/path/node.py:212 fn: msg``
SITE_FORMAT = '[{severity}] [{name}] @{file_name}:{line_number} {function_name}: {message}'
_LINE = re.compile(r'^\[(?P<severity>[A-Z]+)\] \[(?P<name>[^\]]*)\] @(?P<file>[^:\n]+):'
                   r'(?P<line>\d+) (?P<function>[^:\n]+): (?P<message>.*)$', re.MULTILINE)


@dataclass(frozen=True)
class Site:
    """One logger call in the source."""

    path: str                    #: relative to src/, e.g. 'batwing_sim/batwing_sim/node.py'
    line: int                    #: the call's first line
    end_line: int                #: its last line
    function: str                #: the enclosing function's qualified name
    severities: tuple[str, ...]  #: as printed: 'INFO', 'WARN', ...; two for a chosen callee
    prefix: str | None           #: the message's literal start (None: built elsewhere)
    throttled: bool              #: throttle_duration_sec given

    def __str__(self) -> str:
        what = repr(self.prefix) if self.prefix else '(message built elsewhere)'
        return (f'{self.path}:{self.line} {self.function} {"/".join(self.severities)} '
                f'{what}')


@dataclass(frozen=True)
class Line:
    """One log line of a process started with :func:`site_env`."""

    severity: str
    logger: str
    path: str       #: relative to src/ where the file is under it, else as printed
    line: int
    function: str
    message: str


def node_files(src: Path = SRC) -> list[Path]:
    """The modules of src/ (no tests) that call ``get_logger()``."""
    out = []
    for path in sorted(src.glob('*/*/**/*.py')):
        rel = path.relative_to(src).parts
        if 'test' in rel or rel[0] != rel[1]:      # src/<pkg>/<pkg>/...: the package's modules
            continue
        if 'get_logger()' in path.read_text():
            out.append(path)
    return out


def _rel(path: Path | str, src: Path = SRC) -> str:
    """``path`` relative to src/: through symlinks (colcon --symlink-install), or, for a copy
    (build/<pkg>/<pkg>/..., site-packages/<pkg>/...), the module of src/<pkg>/<pkg>/ it is."""
    real = Path(os.path.realpath(path))
    root = Path(os.path.realpath(src))
    try:
        return real.relative_to(root).as_posix()
    except ValueError:
        pass
    parts = real.parts
    for k in range(1, len(parts) - 1):        # parts[k]: the package, parts[k:] its module
        mine = root / parts[k] / Path(*parts[k:])
        if mine.is_file():
            return mine.relative_to(root).as_posix()
    return str(path)


def _literal_prefix(node: ast.expr | None) -> str | None:
    """The literal start of a message expression ('' if it starts with a value)."""
    if node is None:
        return None
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.JoinedStr):
        text = ''
        for part in node.values:
            if not (isinstance(part, ast.Constant) and isinstance(part.value, str)):
                break
            text += part.value
        return text
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
        return _literal_prefix(node.left)
    return None


def _is_get_logger(node: ast.expr) -> bool:
    return (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
            and node.func.attr == 'get_logger')


class _Finder(ast.NodeVisitor):
    def __init__(self, rel: str) -> None:
        self.rel = rel
        self.scope: list[str] = []
        self.aliases: list[set[str]] = [set()]
        self.found: list[Site] = []

    def _function(self, node: ast.FunctionDef | ast.AsyncFunctionDef) -> None:
        names = {t.id for n in ast.walk(node) if isinstance(n, ast.Assign)
                 and _is_get_logger(n.value) for t in n.targets if isinstance(t, ast.Name)}
        self.scope.append(node.name)
        self.aliases.append(names)
        self.generic_visit(node)
        self.aliases.pop()
        self.scope.pop()

    def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
        self._function(node)

    def visit_AsyncFunctionDef(self, node: ast.AsyncFunctionDef) -> None:
        self._function(node)

    def visit_ClassDef(self, node: ast.ClassDef) -> None:
        self.scope.append(node.name)
        self.generic_visit(node)
        self.scope.pop()

    def _severity(self, func: ast.expr) -> str | None:
        if not (isinstance(func, ast.Attribute) and func.attr in SEVERITIES):
            return None
        value = func.value
        if _is_get_logger(value) or (isinstance(value, ast.Name)
                                     and value.id in self.aliases[-1]):
            return SEVERITIES[func.attr]
        return None

    def visit_Call(self, node: ast.Call) -> None:
        func = node.func
        if isinstance(func, ast.IfExp):
            sev = [self._severity(func.body), self._severity(func.orelse)]
            severities = tuple(s for s in sev if s is not None)
        else:
            one = self._severity(func)
            severities = (one,) if one is not None else ()
        if severities:
            message = node.args[0] if node.args else next(
                (k.value for k in node.keywords if k.arg == 'message'), None)
            self.found.append(Site(
                self.rel, node.lineno, node.end_lineno or node.lineno,
                '.'.join(self.scope) or '<module>', severities, _literal_prefix(message),
                any(k.arg == 'throttle_duration_sec' for k in node.keywords)))
        self.generic_visit(node)


def sites(path: Path, src: Path = SRC) -> list[Site]:
    """Every logging call site of one module, in source order."""
    finder = _Finder(_rel(path, src))
    finder.visit(ast.parse(path.read_text(), filename=str(path)))
    return finder.found


def all_sites(src: Path = SRC) -> dict[str, list[Site]]:
    """:func:`sites` of every :func:`node_files` module, keyed by its path under src/."""
    return {_rel(p, src): sites(p, src) for p in node_files(src)}


def site_env(env: Mapping[str, str]) -> dict[str, str]:
    """``env`` with rclpy's console output naming each line's call site (:data:`SITE_FORMAT`)."""
    out = dict(env)
    out['RCUTILS_CONSOLE_OUTPUT_FORMAT'] = SITE_FORMAT
    out['RCUTILS_COLORIZED_OUTPUT'] = '0'
    return out


def lines(output: str, src: Path = SRC) -> list[Line]:
    """The log lines of one process's output (started with :func:`site_env`)."""
    return [Line(m['severity'], m['name'], _rel(m['file'], src), int(m['line']),
                 m['function'], m['message']) for m in _LINE.finditer(output)]


def reached(outputs: Iterable[str], src: Path = SRC) -> list[Line]:
    """Every log line of several processes' outputs."""
    return [ln for out in outputs for ln in lines(out, src)]


def site_of(line: Line, candidates: Iterable[Site]) -> Site | None:
    """The site a line came from (its file, a line of the call, its severity), if any."""
    for s in candidates:
        if s.path == line.path and s.line <= line.line <= s.end_line and \
                line.severity in s.severities:
            return s
    return None


def unreached(paths: Iterable[str], seen: Iterable[Line], src: Path = SRC,
              elsewhere: Mapping[tuple[str, str, str], object] | None = None) -> list[str]:
    """The sites of ``paths`` (relative to src/) that none of ``seen`` came from, one
    severity of a site at a time, less those ``elsewhere`` names ((path, function, severity) -> the
    test that reaches them, checked by tests/test_log_sites.py); empty when all were reached."""
    seen = list(seen)
    elsewhere = elsewhere or {}
    missing = []
    for rel in paths:
        for s in sites(src / rel, src):
            for sev in s.severities:
                if (s.path, s.function, sev) in elsewhere:
                    continue
                if not any(ln.path == s.path and s.line <= ln.line <= s.end_line
                           and ln.severity == sev for ln in seen):
                    missing.append(f'{s} [{sev}]')
    return missing


def assert_reached(paths: Iterable[str], outputs: Iterable[str],
                   elsewhere: Mapping[tuple[str, str, str], object] | None = None) -> list[Line]:
    """Fail, naming them, if any logging site of ``paths`` was not reached in ``outputs``;
    return the lines seen (for the caller's checks of their words)."""
    seen = reached(outputs)
    missing = unreached(paths, seen, elsewhere=elsewhere)
    assert not missing, ('logging call sites no test reached (issue #24; add the path that '
                         'reaches each to this test):\n  ' + '\n  '.join(missing))
    return seen


def find(seen: Iterable[Line], path: str, pattern: str, severity: str | None = None) -> Line:
    """The first line of ``seen`` from ``path`` (under src/) whose message matches
    ``pattern`` (a regular expression, searched); AssertionError naming what was seen else."""
    rx = re.compile(pattern)
    seen = list(seen)
    for ln in seen:
        if ln.path == path and rx.search(ln.message) and \
                (severity is None or ln.severity == severity):
            return ln
    shown = '\n  '.join(f'[{ln.severity}] {ln.path}:{ln.line} {ln.message[:160]}'
                        for ln in seen if ln.path == path)
    raise AssertionError(f'no {severity or ""} line /{pattern}/ from {path}; its lines:\n  '
                         f'{shown}')


def without_packages(env: Mapping[str, str], *packages: str) -> dict[str, str]:
    """``env`` whose AMENT_PREFIX_PATH lacks the install prefixes of ``packages`` (their share
    directories are not found; their Python modules still import): a partly sourced overlay."""
    out = dict(env)
    drop = {str(ROOT / 'install' / p) for p in packages}
    out['AMENT_PREFIX_PATH'] = os.pathsep.join(
        p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p not in drop)
    return out


def patched_main(module: str, patch: str) -> str:
    """Python source that runs ``patch`` (a fault injected: a function replaced to raise) and
    then ``module``'s ``main()`` with the process's arguments, as its console script does:
    ``[sys.executable, '-c', patched_main(...), '--ros-args', ...]``. For sites that only a
    failure of our own code or of rclpy reaches (a defensive ``except``)."""
    return (f'import sys\n{patch}\nfrom {module} import main\n'
            f"sys.exit(main(['{module}', *sys.argv[1:]]))\n")


def script_node(name: str, source: str, env: Mapping[str, str], log_dir: Path,
                params: Mapping[str, object] | None = None,
                preexec_fn: Callable[[], None] | None = None) -> object:
    """A :class:`batwing_testing.NodeProcess` running ``source`` (e.g. :func:`patched_main`)
    with ``python -c`` instead of an installed executable, in the ``batwing`` namespace
    (``preexec_fn``: as subprocess.Popen's, e.g. privileges dropped)."""
    import sys

    import batwing_testing as bt

    class ScriptNode(bt.NodeProcess):
        def __init__(self) -> None:
            self.name = name
            cmd = [sys.executable, '-c', source, '--ros-args', *bt.NAMESPACE_ARGS]
            for key, value in (params or {}).items():
                cmd += ['-p', f'{key}:={bt._param_text(value)}']
            self.cmd = cmd
            log_dir.mkdir(parents=True, exist_ok=True)
            self.log_path = log_dir / f'{name}-{os.getpid()}-{os.urandom(4).hex()}.log'
            self._log = open(self.log_path, 'wb')
            import subprocess
            self.proc = subprocess.Popen(cmd, env=dict(env), stdout=self._log,
                                         stderr=subprocess.STDOUT, start_new_session=True,
                                         preexec_fn=preexec_fn)
    return ScriptNode()


def spin(node):
    """Spin an in-process rclpy node (a test's publisher or client) in a daemon thread:
    (executor, thread); the caller shuts the executor down."""
    import threading

    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    th = threading.Thread(target=ex.spin, daemon=True)
    th.start()
    return ex, th
