"""batwing_common.link_state.LinkState: the values of batwing_msgs/RigStatus.LINK_*."""

from __future__ import annotations

from pathlib import Path
import re

from batwing_common.link_state import LinkState, link_name

RIG_STATUS_MSG = Path(__file__).resolve().parents[2] / 'batwing_msgs' / 'msg' / 'RigStatus.msg'


def test_the_link_states_are_the_message_constants() -> None:
    """Parsed from the .msg file (the wire's statement of them): names and values agree."""
    found = {m[1]: int(m[2]) for m in re.finditer(r'^uint8 LINK_(\w+)=(\d+)', RIG_STATUS_MSG
                                                   .read_text(), re.M)}
    assert found, RIG_STATUS_MSG
    assert found == {s.name: s.value for s in LinkState}


def test_link_name_names_a_value_and_passes_an_unknown_one_through() -> None:
    assert link_name(2) == 'UP' and link_name(LinkState.TIMEOUT) == 'TIMEOUT'
    assert link_name(7) == '7'
