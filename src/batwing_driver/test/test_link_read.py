"""link.read_available, the reader thread's one read per wake-up, on a real pseudo-terminal
(opened by pyserial as the link opens a port: raw, non-blocking)."""

from __future__ import annotations

import os
import threading
import time

import pytest
import serial

from batwing_driver.link import READ_MAX, read_available


@pytest.fixture
def pty_port():
    """(master fd, the slave opened by pyserial) of a fresh pty."""
    master, slave = os.openpty()
    port = serial.Serial(os.ttyname(slave), 115200, timeout=0.02, exclusive=True)
    os.close(slave)
    yield master, port
    port.close()
    try:
        os.close(master)
    except OSError:
        pass


def test_everything_waiting_comes_in_one_read(pty_port):
    master, port = pty_port
    frames = bytes(range(1, 256)) * 8       # 2,040 bytes, several frames' worth
    os.write(master, frames)
    got = b''
    while len(got) < len(frames):           # the pty may hand them over in pieces
        piece = read_available(port.fileno(), 1.0)
        assert piece, 'nothing came within 1 s'
        got += piece
    assert got == frames
    assert len(frames) < READ_MAX


def test_nothing_waiting_returns_empty_after_the_timeout(pty_port):
    _master, port = pty_port
    t0 = time.monotonic()
    assert read_available(port.fileno(), 0.05) == b''
    assert time.monotonic() - t0 >= 0.045


def test_bytes_that_come_during_the_wait_end_it_at_once(pty_port):
    master, port = pty_port
    timer = threading.Timer(0.05, os.write, args=(master, b'\x00hello\x00'))
    timer.start()
    t0 = time.monotonic()
    got = read_available(port.fileno(), 5.0)
    took = time.monotonic() - t0
    timer.join()
    assert got == b'\x00hello\x00'
    assert took < 2.0, took       # the wait ended with the bytes, not at its 5 s timeout


def test_a_port_whose_other_side_closed_is_an_error_not_silence(pty_port):
    """An unplugged board: the link must see DOWN (an exception), never an idle port."""
    master, port = pty_port
    os.close(master)
    with pytest.raises((serial.SerialException, OSError)):
        read_available(port.fileno(), 0.5)
