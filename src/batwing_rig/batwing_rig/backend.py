"""The seam where a rig backend goes: the :class:`RigBackend` Protocol and one registry.

``batwing-fake-rig`` (:func:`batwing_rig.server.main`) serves one backend: a board behind a
pseudo-terminal link and a control socket. Which one is ``--backend NAME``, whose choices are
the registry's names (:data:`BACKENDS`). The shipped ones:

- ``python`` (the default; :mod:`.python_backend`: :class:`batwing_rig.server.RigServer`): the
  firmware emulation, with the line faults;
- ``simavr`` (:mod:`.fil_backend`: :class:`~batwing_rig.fil_backend.FilRigServer`, also
  ``--firmware-in-the-loop``): the real firmware image in simavr on the same plant.

**A third backend is one file**: a module ``batwing_rig/<anything>_backend.py`` whose import
calls :func:`register` with a :class:`Backend` (name, one-line summary, its own command-line
options, a factory). :func:`backends` imports every ``*_backend`` module of the package, so
the new file is found with no other edit (run ``scripts/bootstrap.sh`` once to install it).
The factory returns an object of the :class:`RigBackend` shape (checked by its type, as the
recorder's ``StorageFile``), which it builds from the helpers here: :func:`link_port` /
:func:`unlink_port` (the stable symlink), :func:`act` (the control commands every backend
takes; its own go in :meth:`RigBackend.commands`), :func:`answer` (one control connection),
``batwing_rig.control``'s ``listen_control`` and ``ParentWatch``.

The driver knows backends by name only (batwing_driver imports nothing of this package; it
starts the rig as a process): ``batwing_driver.rig_process.RIG_BACKENDS`` lists the names
driver_node offers as its ``rig_backend`` parameter and hands on as ``--backend NAME``. Each
of them must be registered here (``test_rig_backend.py`` fails otherwise); a backend that
driver_node does not offer is still ``batwing-fake-rig --backend NAME``.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import errno
import importlib
import os
import pkgutil
import re
import socket
from typing import Any, Callable, Protocol

from batwing_rig.control import ParentWatch, control_reply, serve_control_client

#: the backend ``batwing-fake-rig`` runs without ``--backend``
DEFAULT_BACKEND = 'python'

#: one control command of a backend's own: ``command(args, now)`` -> its reply, or None for
#: the usual ``{'ok': True, **state}``; ValueError / IndexError: bad arguments
Command = Callable[[list[str], float], 'dict[str, Any] | None']

#: the commands :func:`act` carries out for every backend, as the unknown-command reply lists
COMMON_COMMANDS = ('state', 'unplug [S]', 'replug', 'reset', 'quit')


class RigBackend(Protocol):
    """One rig backend as ``batwing-fake-rig`` serves it (what its factory returns).

    ``run_rig_server`` reads the paths, sets ``parent.pid`` (``--exit-with-parent``), hands
    ``running`` and ``reset_requested`` to the signals (SIGTERM/SIGINT, SIGUSR1), prints the
    banner with :meth:`info`, then calls :meth:`serve` and, whatever happens, :meth:`close`.
    :func:`act` drives the rest from the control socket."""

    link_path: str            # the stable symlink to the board's port (<dir>/ttyBATWING0)
    control_path: str         # the control socket (<dir>/control.sock)
    parent: ParentWatch       # exit when the driver is gone
    running: bool             # False ends serve() (quit, SIGTERM, SIGINT)
    reset_requested: bool     # SIGUSR1: reset the board in the loop
    replug_at: float | None   # unplug S: replug at this monotonic time

    def serve(self) -> int | None:
        """Run until ``running`` is False; the exit status (None: 0)."""
        ...

    def close(self) -> None:
        """Remove the link and the control socket, stop what serve() ran."""
        ...

    def info(self) -> dict[str, Any]:
        """More fields for the info file (``realtime`` also goes into the banner)."""
        ...

    def state(self, now: float) -> dict[str, Any]:
        """The ``state`` reply (JSON values), at monotonic time ``now``."""
        ...

    def unplug(self) -> None:
        """Close the port and remove the link (the host's device reads EOF/EIO)."""
        ...

    def replug(self) -> None:
        """A new port, the link back."""
        ...

    def reset(self, now: float) -> None:
        """Reboot the board (clock and sequence from zero, motors off, Hello)."""
        ...

    def commands(self) -> dict[str, Command]:
        """The backend's own control commands beyond :data:`COMMON_COMMANDS` (may be empty)."""
        ...


@dataclass(frozen=True)
class Backend:
    """A registry entry: ``open(args, directory)`` builds the backend from batwing-fake-rig's
    parsed command line and the directory of its files; ValueError, RuntimeError and OSError
    (bad options, a build that failed) become one line on stderr and exit status 2.
    ``add_arguments(parser)`` adds the backend's own options (an argument group)."""

    name: str
    summary: str
    open: Callable[[argparse.Namespace, str], RigBackend]
    add_arguments: Callable[[argparse.ArgumentParser], None] | None = None


#: name -> backend, in registration order (batwing-fake-rig --help lists the default first)
BACKENDS: dict[str, Backend] = {}

_NAME = re.compile(r'[a-z][a-z0-9_-]*\Z')


def register(backend: Backend) -> Backend:
    """Add ``backend`` to :data:`BACKENDS` (a backend module calls it at import); returned."""
    if not _NAME.match(backend.name):
        raise ValueError(f'rig backend name {backend.name!r}: expected lower-case letters, '
                         f'digits, - and _, starting with a letter')
    old = BACKENDS.get(backend.name)
    if old is not None and _where(old) != _where(backend):     # not the same module again
        raise ValueError(f'rig backend {backend.name!r} is registered already ({_where(old)})')
    BACKENDS[backend.name] = backend
    return backend


def _where(backend: Backend) -> str:
    return f'{backend.open.__module__}.{backend.open.__qualname__}'


def load_backends(package: str = 'batwing_rig') -> None:
    """Import every ``*_backend`` module of ``package`` (each registers its backend)."""
    pkg = importlib.import_module(package)
    for mod in pkgutil.iter_modules(getattr(pkg, '__path__', [])):
        if mod.name.endswith('_backend'):
            importlib.import_module(f'{package}.{mod.name}')


def backends() -> dict[str, Backend]:
    """The registry with every shipped backend loaded (the ``batwing_rig/*_backend.py``
    modules) and any registered before."""
    load_backends('batwing_rig')
    return BACKENDS


# ---------------------------------------------------------------------- shared by backends
def act(rig: RigBackend, cmd: str, args: list[str], now: float) -> dict[str, Any] | None:
    """Carry out one control command on ``rig`` (host monotonic time ``now``): the common ones
    (:data:`COMMON_COMMANDS`) here, the rest through ``rig.commands()``. Its reply, or None
    for the usual one (:func:`batwing_rig.control.control_reply`)."""
    if cmd == 'state':
        return None
    if cmd == 'unplug':
        rig.unplug()
        rig.replug_at = now + float(args[0]) if args else None
    elif cmd == 'replug':
        rig.replug_at = None
        rig.replug()
    elif cmd == 'reset':
        rig.reset(now)
    elif cmd == 'quit':
        rig.running = False
    else:
        own = rig.commands()
        command = own.get(cmd)
        if command is None:
            takes = ', '.join([*COMMON_COMMANDS, *own])
            return {'ok': False, 'error': f'unknown command {cmd!r} (this rig takes {takes})'}
        return command(args, now)
    return None


def replug_if_due(rig: RigBackend, now: float) -> None:
    """``unplug S``'s replug, once its time has come (called by the backend's loop)."""
    if rig.replug_at is not None and now >= rig.replug_at:
        rig.replug_at = None
        rig.replug()


def answer(rig: RigBackend, conn: socket.socket, now: float,
           failures: tuple[type[Exception], ...] = ()) -> None:
    """Serve one control connection of ``rig``: one command line in, one JSON reply out
    (``failures``: the exceptions of the backend that become ``{'ok': False, ...}``)."""
    serve_control_client(conn, lambda line: control_reply(
        line, lambda cmd, args: act(rig, cmd, args, now), lambda: rig.state(now), failures))


def answer_pending(rig: RigBackend, ctl: socket.socket, now: float,
                   failures: tuple[type[Exception], ...] = ()) -> None:
    """The control socket was readable: accept the connection and :func:`answer` it (quiet
    when it is gone again, or a signal interrupted the accept). Both backends' serve loops."""
    try:
        conn, _ = ctl.accept()
    except (BlockingIOError, InterruptedError):
        return
    except OSError as exc:
        if exc.errno != errno.EINTR:
            raise
        return
    answer(rig, conn, now, failures)


def link_port(device: str, link_path: str) -> None:
    """Point ``link_path`` at the port ``device`` (``/dev/pts/N``), as a board's
    ``/dev/serial/by-id/...`` link: a new link renamed over the old one, never missing."""
    tmp = f'{link_path}.tmp{os.getpid()}'
    if os.path.lexists(tmp):
        os.unlink(tmp)
    os.symlink(device, tmp)
    os.replace(tmp, link_path)


def unlink_port(link_path: str, device: str | None = None) -> None:
    """Remove the link (only if it still points at ``device``, when given); quiet if gone."""
    try:
        if device is None or (os.path.islink(link_path)
                              and os.readlink(link_path) == device):
            os.unlink(link_path)
    except OSError:
        pass


__all__ = ['BACKENDS', 'Backend', 'COMMON_COMMANDS', 'Command', 'DEFAULT_BACKEND',
           'RigBackend', 'act', 'answer', 'backends', 'link_port', 'load_backends', 'register',
           'replug_if_due', 'unlink_port']
