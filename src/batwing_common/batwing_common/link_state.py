"""The serial link's states, one home for every package (ROS-free).

The values are ``batwing_msgs/RigStatus.LINK_*`` (``RigStatus.link_state``); the message file
states them for the wire and src/batwing_common/test/test_common_link_state.py fails if the
two drift. The driver's link (batwing_driver.link) runs through these states, the driver
publishes them, and batwing-run, the profile and the tests read them by name
(``LinkState.UP``), never by number.
"""

from __future__ import annotations

import enum


class LinkState(enum.IntEnum):
    """Same values as batwing_msgs/RigStatus.LINK_*."""

    DOWN = 0          # no device (path absent, cannot be opened, unplugged)
    CONNECTING = 1    # port open, waiting for the hello frame
    UP = 2            # hello seen, frames arriving
    TIMEOUT = 3       # port open but the device went silent


def link_name(value: int) -> str:
    """The name of a ``RigStatus.link_state`` value (``'UP'``), the number itself if unknown."""
    try:
        return LinkState(value).name
    except ValueError:
        return str(value)


__all__ = ['LinkState', 'link_name']
