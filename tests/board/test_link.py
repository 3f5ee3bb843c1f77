"""The link layer alone: frames over a real pty, against the emulator, with no request layer."""

from __future__ import annotations

import time

import pytest

from sonar_env.board import messages as msg
from sonar_env.board.link import LinkStats, SerialLink, open_hint
from sonar_env.board.protocol import MessageType


def test_a_frame_goes_out_under_the_next_seq_and_its_reply_comes_back(emulator) -> None:
    stats = LinkStats()
    link = SerialLink(emulator.port, stats=stats)
    link.open()
    try:
        seq = link.send(MessageType.HELLO, b"", session=None)
        assert seq == 1 and link.seq == 1 and stats.requests == 1 and stats.bytes_sent > 0
        deadline = time.monotonic() + 2.0
        frame = link.next_frame(deadline)
        while frame is not None and frame.type == MessageType.READY:
            frame = link.next_frame(deadline)
        assert frame is not None and frame.type == MessageType.HELLO_REPLY and frame.seq == seq
        assert msg.Hello.unpack(frame.payload).n_transducers == 4
        assert stats.bytes_received > 0
        # Nothing more was asked: the next read times out empty, at its deadline.
        t0 = time.monotonic()
        assert link.next_frame(t0 + 0.05) is None
        assert time.monotonic() - t0 < 1.0
    finally:
        link.close()
    assert not link.is_open
    link.close()  # idempotent


def test_sequence_numbers_wrap_past_zero() -> None:
    link = SerialLink("loop://")
    link.seq = 0xFFFF
    assert link.next_seq() == 1  # 0 is the board's unsolicited READY


def test_an_unopenable_port_is_explained() -> None:
    link = SerialLink("/dev/does-not-exist-sonar")
    with pytest.raises(OSError) as err:
        link.open()
    hint = open_hint(link.url, err.value)
    assert "/dev/does-not-exist-sonar" in hint and "port name" in hint
