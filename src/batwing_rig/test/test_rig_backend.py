"""The rig-backend seam (batwing_rig.backend): one Protocol, one registry, a third backend in
one file.

The third backend here is a loopback plug (what the host writes comes back), defined and
registered in this file only; it runs through batwing-fake-rig's own main() in this process
(argparse choices, its factory, run_rig_server's banner and info file, the signals, the
control socket through the driver's client, RigControl) without touching any other file.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import select
import signal
import sys
import threading
import time
import tty
from typing import Any

import pytest

from batwing_driver.rig_process import RIG_BACKENDS, RigControl, RigControlError
from batwing_rig import backend as rb
from batwing_rig.control import ParentWatch, listen_control
from batwing_testing import wait_until

#: the methods and attributes of the Protocol (3.11 has no typing.get_protocol_members)
PROTOCOL_METHODS = sorted(n for n, v in vars(rb.RigBackend).items()
                          if inspect.isfunction(v) and not n.startswith('_'))
PROTOCOL_ATTRS = sorted(rb.RigBackend.__annotations__)


class LoopbackRig:
    """A third rig backend: a loopback plug behind the link (each byte the host writes comes
    back, upper-cased with ``--loopback-upper``)."""

    def __init__(self, directory: str, link_name: str, upper: bool) -> None:
        self.link_path = os.path.join(directory, link_name)
        self.control_path = os.path.join(directory, 'control.sock')
        self.parent = ParentWatch()
        self.running = True
        self.reset_requested = False
        self.replug_at: float | None = None
        self.upper = upper
        self.echoed = 0
        self.resets = 0
        self.pty: tuple[int, int] | None = None
        self.ctl = listen_control(self.control_path)
        self.replug()

    def replug(self) -> None:
        if self.pty is None:
            master, slave = os.openpty()
            tty.setraw(slave)
            self.pty = (master, slave)
            rb.link_port(os.ttyname(slave), self.link_path)

    def unplug(self) -> None:
        if self.pty is not None:
            rb.unlink_port(self.link_path, os.ttyname(self.pty[1]))
            for fd in self.pty:
                os.close(fd)
            self.pty = None

    def reset(self, now: float) -> None:
        self.resets += 1

    def commands(self) -> dict[str, rb.Command]:
        return {'echoed': lambda args, now: {'ok': True, 'echoed': self.echoed}}

    def info(self) -> dict[str, Any]:
        return {'loopback_upper': self.upper}

    def state(self, now: float) -> dict[str, Any]:
        return {'backend': 'loopback', 'plugged': self.pty is not None, 'resets': self.resets,
                'echoed': self.echoed}

    def serve(self) -> int:
        deadline = time.monotonic() + 30.0     # a test that lost its client fails, not hangs
        while self.running:
            now = time.monotonic()
            if now > deadline:
                return 1
            if self.reset_requested:
                self.reset_requested = False
                self.reset(now)
            rb.replug_if_due(self, now)
            rlist: list[Any] = [self.ctl] + ([self.pty[0]] if self.pty else [])
            try:
                readable, _, _ = select.select(rlist, [], [], 0.02)
            except InterruptedError:
                continue
            if self.pty is not None and self.pty[0] in readable:
                data = os.read(self.pty[0], 4096)
                os.write(self.pty[0], data.upper() if self.upper else data)
                self.echoed += len(data)
            if self.ctl in readable:
                conn, _ = self.ctl.accept()
                rb.answer(self, conn, time.monotonic())
        return 0

    def close(self) -> None:
        self.unplug()
        self.ctl.close()
        os.unlink(self.control_path)


def _add_loopback_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument_group('loopback').add_argument('--loopback-upper', action='store_true')


def _open_loopback(args: argparse.Namespace, directory: str) -> LoopbackRig:
    return LoopbackRig(directory, args.link_name, args.loopback_upper)


@pytest.fixture
def loopback():
    """The third backend registered (and gone again), the signals batwing-fake-rig's main()
    installs put back."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT, signal.SIGUSR1)}
    spec = rb.register(rb.Backend('loopback', 'a loopback plug (test_rig_backend.py)',
                                  _open_loopback, _add_loopback_arguments))
    try:
        yield spec
    finally:
        rb.BACKENDS.pop('loopback', None)
        for s, handler in saved.items():
            signal.signal(s, handler)


def test_the_shipped_backends_register_themselves_from_their_own_modules() -> None:
    registry = rb.backends()
    assert registry['python'].open.__module__ == 'batwing_rig.python_backend'
    assert registry['simavr'].open.__module__ == 'batwing_rig.fil_backend'
    assert rb.DEFAULT_BACKEND in registry


def test_every_backend_the_driver_offers_is_registered_here() -> None:
    # batwing_driver knows backends by name only (it does not import this package)
    assert set(RIG_BACKENDS) <= set(rb.backends()), (RIG_BACKENDS, list(rb.backends()))
    assert RIG_BACKENDS[0] == rb.DEFAULT_BACKEND


@pytest.mark.parametrize('module,cls', [('batwing_rig.server', 'RigServer'),
                                        ('batwing_rig.fil_backend', 'FilRigServer')])
def test_the_shipped_backends_have_the_protocols_members(module: str, cls: str) -> None:
    # Building either needs a pty and the plant (and simavr): their classes are read instead.
    import importlib
    klass = getattr(importlib.import_module(module), cls)
    source = inspect.getsource(klass)
    for name in PROTOCOL_METHODS:
        ours = inspect.signature(getattr(rb.RigBackend, name))
        theirs = inspect.signature(getattr(klass, name))
        assert list(theirs.parameters)[:len(ours.parameters)] == list(ours.parameters), name
    for name in PROTOCOL_ATTRS:
        assert f'self.{name} = ' in source or f'self.{name}: ' in source, (cls, name)


def test_the_command_line_offers_the_registry_and_each_backends_options(
        loopback: rb.Backend, capsys: pytest.CaptureFixture[str]) -> None:
    from batwing_rig.server import build_parser
    ap = build_parser()
    assert ap.parse_args([]).backend == 'python'
    assert ap.parse_args(['--firmware-in-the-loop']).backend == 'simavr'
    args = ap.parse_args(['--backend', 'loopback', '--loopback-upper'])
    assert args.backend == 'loopback' and args.loopback_upper
    with pytest.raises(SystemExit) as info:
        ap.parse_args(['--backend', 'nope'])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'nope'" in err
    assert all(repr(n) in err for n in ('python', 'simavr', 'loopback'))
    assert 'a loopback plug' in ap.format_help()


def test_register_refuses_a_bad_name_and_a_second_backend_under_a_taken_one(
        loopback: rb.Backend) -> None:
    with pytest.raises(ValueError, match="'Loop Back'"):
        rb.register(rb.Backend('Loop Back', '', _open_loopback))
    with pytest.raises(ValueError, match="'loopback' is registered already"):
        rb.register(rb.Backend('loopback', '', lambda args, d: _open_loopback(args, d)))
    assert rb.register(loopback) is loopback          # the same one again (a re-import)


def test_a_third_backend_in_one_file_runs_through_batwing_fake_rigs_main(
        loopback: rb.Backend, tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    from batwing_rig import server
    info_file = tmp_path / 'rig.json'
    results: dict[str, Any] = {}

    def host() -> None:         # what driver_node and the tests do with a rig, in a thread
        try:
            wait_until(info_file.exists, 10.0, what='the rig info file')
            info = json.loads(info_file.read_text())
            results['info'] = info
            ctl = RigControl(info['control'])
            fd = os.open(info['port'], os.O_RDWR | os.O_NOCTTY)
            tty.setraw(fd)
            os.write(fd, b'hello')
            got = bytearray()

            def echoed() -> bool:
                if select.select([fd], [], [], 0.0)[0]:
                    got.extend(os.read(fd, 64))
                return len(got) >= 5
            wait_until(echoed, 5.0, what='the echo of 5 bytes')
            os.close(fd)
            results['echo'] = bytes(got)
            results['state'] = ctl.state()
            results['echoed'] = ctl.command('echoed')
            ctl.command('unplug')
            results['unplugged'] = os.path.lexists(info['port'])
            ctl.command('replug')
            results['replugged'] = os.readlink(info['port']).startswith('/dev/pts/')
            ctl.command('unplug 0.1')
            wait_until(lambda: os.path.lexists(info['port']), 5.0,
                       what='the timed replug of unplug 0.1')
            ctl.command('reset')
            os.kill(os.getpid(), signal.SIGUSR1)           # a reset by signal, in the loop
            wait_until(lambda: ctl.state()['resets'] == 2, 5.0, what='the SIGUSR1 reset')
            try:
                ctl.command('fly')
            except RigControlError as exc:
                results['fly'] = str(exc)
            results['bad'] = _error_of(ctl, 'unplug soon')
        except BaseException as exc:          # reported by the test, not lost in the thread
            results['error'] = exc
        finally:
            try:
                RigControl(str(tmp_path / 'control.sock')).command('quit')
            except RigControlError:
                pass

    client = threading.Thread(target=host, daemon=True)
    client.start()
    rc = server.main(['--backend', 'loopback', '--loopback-upper', '--dir', str(tmp_path),
                      '--info-file', str(info_file)])
    client.join(10.0)
    assert 'error' not in results, results['error']
    assert rc == 0
    banner = capsys.readouterr().out.splitlines()[0]
    assert banner.startswith(f'BATWING_RIG port={tmp_path}/ttyBATWING0 control=')
    assert banner.endswith(' realtime=off backend=loopback')
    assert results['info']['backend'] == 'loopback' and results['info']['loopback_upper']
    assert results['info']['pid'] == os.getpid()
    assert results['echo'] == b'HELLO'
    assert results['state']['ok'] and results['state']['plugged']
    assert results['echoed'] == {'ok': True, 'echoed': 5}
    assert results['unplugged'] is False and results['replugged']
    assert results['fly'] == ("rig control 'fly': unknown command 'fly' (this rig takes "
                              "state, unplug [S], replug, reset, quit, echoed)")
    assert results['bad'].startswith("bad arguments for 'unplug'")
    # run_rig_server's end: the backend closed, its files gone
    assert not info_file.exists() and not (tmp_path / 'control.sock').exists()
    assert not os.path.lexists(tmp_path / 'ttyBATWING0')


def _error_of(ctl: RigControl, line: str) -> str:
    try:
        ctl.command(line)
    except RigControlError as exc:
        return str(exc).split(': ', 1)[1]
    return ''


def test_load_backends_finds_a_backend_module_by_its_name(tmp_path, monkeypatch) -> None:
    # the convention that makes a third backend one file: any ``*_backend`` module of the
    # package registers itself when backends() / load_backends() imports it
    pkg = tmp_path / 'third_rigs'
    pkg.mkdir()
    (pkg / '__init__.py').write_text('')
    (pkg / 'mute_backend.py').write_text(
        'from batwing_rig.backend import Backend, register\n\n\n'
        'def open_mute(args, directory):\n    raise RuntimeError("a board that is not there")\n'
        '\n\nregister(Backend("mute", "nothing behind the link", open_mute))\n')
    (pkg / 'helpers.py').write_text('raise ImportError("not a backend: not imported")\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        rb.load_backends('third_rigs')
        assert rb.BACKENDS['mute'].summary == 'nothing behind the link'
        assert 'third_rigs.helpers' not in sys.modules
        from batwing_rig.server import main
        assert main(['--backend', 'mute', '--dir', str(tmp_path / 'rig')]) == 2
    finally:
        rb.BACKENDS.pop('mute', None)
        for name in ('third_rigs', 'third_rigs.mute_backend'):
            sys.modules.pop(name, None)
