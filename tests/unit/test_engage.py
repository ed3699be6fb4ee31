"""The engagement policy (ni_mav.service.engage.next_request): when to arm and to ask for the mode."""

from __future__ import annotations

import math
from dataclasses import replace

from ni_mav.config import EngageConfig
from ni_mav.service.engage import REFUSED_RETRY_S, EngageInputs, Request, next_request

ARMING = EngageConfig(arm=True)
READY = EngageInputs(streaming_for=2.0, armed=False, clear_for=10.0, since_exit=math.inf,
                     since_request=math.inf)


def test_arms_first_then_asks_for_the_mode():
    assert next_request(ARMING, 1.0, READY) is Request.ARM
    assert next_request(ARMING, 1.0, replace(READY, armed=True)) is Request.OFFBOARD
    assert next_request(EngageConfig(arm=False), 1.0, READY) is None


def test_waits_for_the_stream_and_a_quiet_spell():
    assert next_request(ARMING, 1.0, replace(READY, streaming_for=0.5)) is None
    assert next_request(ARMING, 1.0, replace(READY, clear_for=0.5)) is None


def test_a_refused_request_is_retried_sooner_than_an_unanswered_one():
    pending = replace(READY, since_request=REFUSED_RETRY_S + 0.01)
    assert next_request(ARMING, 1.0, pending) is None                      # no answer: wait
    assert next_request(ARMING, 1.0, replace(pending, last_refused=True)) is Request.ARM


def test_an_accepted_arm_is_followed_by_the_mode_request_at_once():
    """The HEARTBEAT may show the armed flag up to a second later; the ACK already says it."""
    just_armed = replace(READY, since_request=0.01, armed_by_last_request=True)
    assert next_request(ARMING, 1.0, just_armed) is Request.OFFBOARD
