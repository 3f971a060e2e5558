"""control_reply: the control socket's one reply per line, shared by both rig backends."""

from __future__ import annotations

from batwing_rig.control import control_reply


def _act(cmd: str, args: list[str]):
    if cmd == 'state':
        return None
    if cmd == 'unplug':
        float(args[0])
        return None
    if cmd == 'busted':
        raise RuntimeError('harness gone')
    return {'ok': False, 'error': f'unknown command {cmd!r}'}


def test_replies_for_every_kind_of_line():
    state = {'plugged': True}
    assert control_reply('state', _act, lambda: state) == {'ok': True, 'plugged': True}
    assert control_reply('  unplug 0.5 ', _act, lambda: state)['ok'] is True
    assert control_reply('', _act, lambda: state) == {'ok': False, 'error': 'empty command'}
    bad = control_reply('unplug soon', _act, lambda: state)
    assert not bad['ok'] and bad['error'].startswith("bad arguments for 'unplug'")
    assert control_reply('unplug', _act, lambda: state)['error'].startswith('bad arguments')
    assert control_reply('fly', _act, lambda: state) == {'ok': False,
                                                         'error': "unknown command 'fly'"}
    assert control_reply('busted', _act, lambda: state, (RuntimeError,)) == {
        'ok': False, 'error': 'harness gone'}
