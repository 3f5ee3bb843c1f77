"""The board's framing as pure functions: COBS, CRC-32 frames, payloads, faults, scene JSON.

Framer tests in pymodbus' manner: whole frames, split in two at every point, byte by
byte, with garbage before, inside and after; then corruption fuzzing (0 frames accepted
silently), resync after garbage and a bounded buffer under noise.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from sonar_env.board import messages as msg
from sonar_env.board.errors import FrameError
from sonar_env.board.faults import FaultInjector, FaultSpec, FrameFate, parse_faults
from sonar_env.board.protocol import (
    MAX_PAYLOAD,
    Frame,
    FrameDecoder,
    MessageType,
    cobs_decode,
    cobs_encode,
    decode,
    encode,
    max_encoded_size,
    unframe,
)
from sonar_env.scene import Cylinder, Scene, Wall
from sonar_env.scene_io import scene_from_dict, scene_from_json, scene_to_json


def reference_cobs(data: bytes) -> bytes:
    """Cheshire & Baker's COBS, written the textbook way (the oracle for the fast one)."""
    out, block = bytearray(), bytearray()
    for b in data:
        if b == 0:
            out += bytes([len(block) + 1]) + block
            block = bytearray()
        else:
            block.append(b)
            if len(block) == 254:
                out += b"\xff" + block
                block = bytearray()
    out += bytes([len(block) + 1]) + block
    return bytes(out)


EDGE_CASES = [
    b"",
    b"\x00",
    b"\x00\x00",
    b"\x01",
    b"\x11\x22\x00\x33",
    bytes(range(1, 254)),
    bytes(range(1, 255)),  # exactly 254 non-zero bytes
    bytes(range(1, 256)),
    bytes(range(256)),
    b"\x01" * 254 + b"\x00",
    b"\x01" * 508,
    b"\x00" * 300,
]


@pytest.mark.parametrize("data", EDGE_CASES, ids=lambda d: f"{len(d)}B")
def test_cobs_matches_the_textbook_and_round_trips(data: bytes) -> None:
    enc = cobs_encode(data)
    assert 0 not in enc
    assert enc == reference_cobs(data)
    assert cobs_decode(enc) == data
    assert len(enc) <= len(data) + len(data) // 254 + 1


def test_cobs_random_round_trip() -> None:
    rng = np.random.default_rng(0)
    for _ in range(300):
        n = int(rng.integers(0, 2000))
        # Zero-heavy, like int16 samples of small values.
        data = (rng.integers(0, 256, n) * (rng.random(n) < 0.6)).astype(np.uint8).tobytes()
        enc = cobs_encode(data)
        assert enc == reference_cobs(data) and cobs_decode(enc) == data


def test_cobs_decode_refuses_zero_and_truncation() -> None:
    with pytest.raises(FrameError, match="zero"):
        cobs_decode(b"\x03\x01\x00")
    with pytest.raises(FrameError, match="truncated"):
        cobs_decode(b"\x05\x01\x02")


FRAMES = [
    Frame(MessageType.HELLO, 1),
    Frame(MessageType.DATA, 65535, bytes(range(256)) * 9),
    Frame(MessageType.ERROR, 7, b"\x00\x00\x00"),
    Frame(MessageType.SET_POSE, 300, msg.SetPose(0.1, -0.2, math.pi).pack()),
]


@pytest.mark.parametrize("frame", FRAMES, ids=lambda f: MessageType(f.type).name)
def test_whole_frame(frame: Frame) -> None:
    wire = encode(frame)
    assert wire[0] == 0 and wire[-1] == 0 and 0 not in wire[1:-1]
    # The leading zero is an empty packet; the frame follows.
    assert decode(wire) == (None, 1)
    assert decode(wire[1:]) == (frame, len(wire) - 1)
    assert unframe(wire[1:-1]) == frame


@pytest.mark.parametrize("frame", FRAMES, ids=lambda f: MessageType(f.type).name)
def test_split_frame_at_every_point(frame: Frame) -> None:
    wire = encode(frame)
    for cut in range(len(wire) + 1):
        dec = FrameDecoder()
        assert dec.feed(wire[:cut]) + dec.feed(wire[cut:]) == [frame]


def test_byte_by_byte_and_incomplete() -> None:
    frame = FRAMES[1]
    wire = encode(frame)
    dec = FrameDecoder()
    got = [f for b in wire for f in dec.feed(bytes([b]))]
    assert got == [frame]
    assert dec.buffered == 0
    assert decode(wire[1:-1]) == (None, 0)  # no delimiter yet: read more


def test_garbage_before_inside_and_after() -> None:
    a, b, c = FRAMES[0], FRAMES[1], FRAMES[3]
    wire_b = encode(b)
    garbage = b"\x17\xff\x00\x42junk\x00\x00\x99"
    # Before and after: every frame survives (each starts with its own zero).
    dec = FrameDecoder()
    assert dec.feed(garbage + encode(a) + garbage + encode(c) + garbage + b"\x00") == [a, c]
    # Inside: the frame hit is lost, its neighbours are not.
    inside = wire_b[:100] + b"\x13\x37" + wire_b[100:]
    dec = FrameDecoder()
    assert dec.feed(encode(a) + inside + encode(c)) == [a, c]
    assert dec.rejected >= 1


@pytest.mark.parametrize(
    ("packet", "reason"),
    [
        (cobs_encode(b"\x41\x01\x00"), "shorter"),
        (cobs_encode(b"\x41\x01\x00\x05\x00" + b"abcd" + b"\x00" * 4), "CRC"),
    ],
)
def test_unframe_says_what_is_wrong(packet: bytes, reason: str) -> None:
    with pytest.raises(FrameError, match=reason):
        unframe(packet)


def test_length_and_version_are_checked() -> None:
    import struct
    import zlib

    def packet(header: bytes, payload: bytes) -> bytes:
        raw = header + payload
        return cobs_encode(raw + struct.pack("<I", zlib.crc32(raw)))

    with pytest.raises(FrameError, match="length field"):
        unframe(packet(struct.pack("<BHH", 0x41, 1, 5), b"abc"))
    with pytest.raises(FrameError, match="version 2"):
        unframe(packet(struct.pack("<BHH", 0x81, 1, 3), b"abc"))


def test_every_single_bit_flip_is_caught() -> None:
    frame = Frame(MessageType.DATA, 42, bytes(range(40)))
    raw = bytearray(cobs_decode(encode(frame)[1:-1]))
    for i, bit in itertools.product(range(len(raw)), range(8)):
        bad = bytearray(raw)
        bad[i] ^= 1 << bit
        with pytest.raises(FrameError):
            unframe(cobs_encode(bytes(bad)))


def test_frame_fields_are_validated() -> None:
    with pytest.raises(ValueError, match="6-bit"):
        Frame(0x40, 1)
    with pytest.raises(ValueError, match="u16"):
        Frame(MessageType.HELLO, 70000)
    with pytest.raises(ValueError, match="exceeds"):
        Frame(MessageType.DATA, 1, b"x" * (MAX_PAYLOAD + 1))


def _mangle(rng: np.random.Generator, wire: bytes) -> bytes:
    """One random corruption: bit flips, a drop, an insert, a truncation, a swap or a repeat."""
    b = bytearray(wire)
    kind = int(rng.integers(6))
    if kind == 0:
        for _ in range(int(rng.integers(1, 4))):
            b[int(rng.integers(len(b)))] ^= 1 << int(rng.integers(8))
    elif kind == 1:
        del b[int(rng.integers(len(b)))]
    elif kind == 2:
        b.insert(int(rng.integers(len(b) + 1)), int(rng.integers(256)))
    elif kind == 3:
        b = b[: int(rng.integers(1, len(b)))]
    elif kind == 4:
        i = int(rng.integers(1, len(b) - 2))
        b[i], b[i + 1] = b[i + 1], b[i]
    else:
        i, n = int(rng.integers(1, len(b) - 2)), int(rng.integers(1, 8))
        b[i:i] = b[i : i + n]
    return bytes(b)


def corruption_trial(n_frames: int, seed: int) -> tuple[int, int, int]:
    """Send ``n_frames`` random frames, each corrupted; return (accepted_wrong, intact, sent)."""
    rng = np.random.default_rng(seed)
    dec = FrameDecoder()
    wrong = intact = 0
    for i in range(n_frames):
        payload = rng.integers(0, 256, int(rng.integers(0, 48))).astype(np.uint8).tobytes()
        frame = Frame(int(rng.choice(list(MessageType))), i & 0xFFFF, payload)
        for got in dec.feed(_mangle(rng, encode(frame)) + b"\x00"):
            if got == frame:
                intact += 1  # the corruption missed the frame (a delimiter, a no-op swap)
            else:
                wrong += 1
    return wrong, intact, n_frames


def test_corrupted_frames_are_never_accepted_silently() -> None:
    wrong, _, sent = corruption_trial(10_000, seed=1)
    assert wrong == 0 and sent == 10_000


@pytest.mark.slow
def test_a_million_corrupted_frames() -> None:
    wrong, intact, sent = corruption_trial(1_000_000, seed=2)
    print(f"corruption: {sent} frames, {wrong} accepted wrongly, {intact} unharmed")
    assert wrong == 0


def test_resync_after_a_garbage_burst_loses_at_most_one_frame() -> None:
    rng = np.random.default_rng(3)
    frames = [
        Frame(MessageType.DATA, i, bytes(rng.integers(0, 256, 200, dtype=np.uint8)))
        for i in range(40)
    ]
    for trial in range(50):
        burst = rng.integers(0, 256, int(rng.integers(1, 3000)), dtype=np.uint8).tobytes()
        wires = [encode(f) for f in frames]
        k = int(rng.integers(1, len(frames) - 1))
        if trial % 2:  # the burst lands inside frame k
            cut = int(rng.integers(1, len(wires[k]) - 1))
            wires[k] = wires[k][:cut] + burst + wires[k][cut:]
        else:  # between frames k-1 and k
            wires[k] = burst + wires[k]
        got = FrameDecoder().feed(b"".join(wires))
        assert set(got) <= set(frames)
        assert len(frames) - len(got) <= 1


def test_noise_keeps_the_buffer_bounded() -> None:
    rng = np.random.default_rng(4)
    dec = FrameDecoder()
    bound = max_encoded_size(MAX_PAYLOAD)
    peak, accepted = 0, 0
    for i in range(160):  # 10 MB: half with zeros, half without (one endless "frame")
        block = rng.integers(0 if i % 2 else 1, 256, 65536, dtype=np.uint8).tobytes()
        accepted += len(dec.feed(block))
        peak = max(peak, dec.buffered)
    assert accepted == 0
    assert peak <= bound
    frame = FRAMES[1]
    assert dec.feed(encode(frame)) == [frame]  # and it still decodes afterwards


# ----------------------------------------------------------------------------- payloads
PAYLOADS = [
    msg.Ready(1, 0, msg.ResetCause.RESET_PIN),
    msg.Hello(
        protocol_major=1,
        protocol_minor=0,
        firmware=(1, 2, 3),
        board_id=0xDEADBEEF01,
        flags=3,
        adc_bits=14,
        sample_rate_hz=200000,
        n_samples=1024,
        max_samples=1024,
        carrier_hz=50000,
        burst_cycles=16,
        chunk_samples=1024,
        baud=921600,
        positions_um=((0, -75000), (0, -25000), (0, 25000), (0, 75000)),
    ),
    msg.Config((3, 1, 0, 2), 16, 200000, 512, -150),
    msg.Acquire(msg.FULL_MATRIX),
    msg.Acquire(2, 0xFFFF_FFFF_FFFF_FFFF),
    msg.DataHeader(7, 3, 16, 255, 4, 1024, 2015, 1),
    msg.Read(9, 2, 5),
    msg.Status(1234, msg.NO_TEMPERATURE, 0, 10, 2, 9),
    msg.SetPose(0.25, -1.5, 3.0),
    msg.ErrorReply(msg.ErrorCode.BAD_VALUE, MessageType.CONFIGURE, "n_samples 5000 > 1024"),
]


@pytest.mark.parametrize("payload", PAYLOADS, ids=lambda p: type(p).__name__)
def test_payloads_round_trip_and_refuse_a_wrong_size(payload: object) -> None:
    cls = type(payload)
    data = payload.pack()  # type: ignore[attr-defined]
    if cls is msg.DataHeader:
        assert len(data) == msg.DataHeader.SIZE
    assert cls.unpack(data) == payload  # type: ignore[attr-defined]
    if cls is not msg.ErrorReply:
        with pytest.raises(FrameError):
            cls.unpack(data + b"\x01")  # type: ignore[attr-defined]


def test_hello_positions_are_exact_in_metres() -> None:
    hello = PAYLOADS[1]
    assert isinstance(hello, msg.Hello)
    assert hello.positions == ((0.0, -0.075), (0.0, -0.025), (0.0, 0.025), (0.0, 0.075))
    assert hello.n_transducers == 4 and hello.has_temperature and hello.is_emulator
    assert "1024 samples at 200 kHz" in hello.describe()


def test_temperature_encoding() -> None:
    assert msg.centi(None) == msg.NO_TEMPERATURE
    assert msg.DataHeader(1, 0, 1, 0, 1, 16, msg.centi(21.37)).temperature_c == 21.37
    assert msg.Status(0, msg.NO_TEMPERATURE, 0, 0, 0, 0).temperature_c is None


# ----------------------------------------------------------------------------- faults
def test_parse_faults() -> None:
    spec = parse_faults("corrupt=1e-5, drop=2e-5,insert=0,delay_ms=3,silence_after=4")
    assert spec == FaultSpec(corrupt=1e-5, drop=2e-5, delay_ms=3, silence_after=4)
    assert parse_faults("") == FaultSpec() and not FaultSpec().any
    with pytest.raises(ValueError, match="unknown fault 'bogus'"):
        parse_faults("bogus=1")
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_faults("corrupt")
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        parse_faults("drop=2")
    with pytest.raises(ValueError, match="integer"):
        parse_faults("disconnect_after=1.5")


def test_fault_injector_rates_and_fates() -> None:
    data = bytes(range(1, 256)) * 400  # 102 kB
    inj = FaultInjector(FaultSpec(corrupt=1e-3, drop=1e-3, insert=1e-3), np.random.default_rng(0))
    out = inj.mangle(data)
    assert 50 < inj.corrupted < 160 and 50 < inj.dropped < 160 and 50 < inj.inserted < 160
    assert len(out) == len(data) + inj.inserted - inj.dropped
    clean = FaultInjector(FaultSpec(), np.random.default_rng(0))
    assert clean.mangle(data) is data
    fates = FaultInjector(FaultSpec(silence_after=2), np.random.default_rng(0))
    assert [fates.fate() for _ in range(3)] == [FrameFate.SEND, FrameFate.SEND, FrameFate.SILENT]
    cut = FaultInjector(FaultSpec(disconnect_after=1), np.random.default_rng(0))
    assert [cut.fate() for _ in range(2)] == [FrameFate.SEND, FrameFate.DISCONNECT]


# ----------------------------------------------------------------------------- scene JSON
def test_scene_json_round_trips_bit_for_bit() -> None:
    scene = Scene(
        [Cylinder(0.1 + 0.2, -1 / 3, 0.0125), Cylinder(1e-17, 2.0)],
        [Wall((0.0, -1.0), (math.pi, 1.0))],
    )
    assert scene_from_json(scene_to_json(scene)) == scene
    assert scene_from_json("{}") == Scene()


def test_scene_json_accepts_lists_and_poles_and_refuses_junk() -> None:
    scene = scene_from_dict({"poles": [[0.6, 0.0], [0.7, 0.1, 0.02]], "walls": [[[0, 0], [1, 0]]]})
    assert scene.cylinders[1] == Cylinder(0.7, 0.1, 0.02) and len(scene.walls) == 1
    with pytest.raises(ValueError, match="not valid JSON"):
        scene_from_json("{")
    with pytest.raises(ValueError, match="unknown keys"):
        scene_from_dict({"cylinders": [], "robots": []})
    with pytest.raises(ValueError, match="cylinder 0"):
        scene_from_dict({"cylinders": [[1.0]]})
    with pytest.raises(ValueError, match="wall 0"):
        scene_from_dict({"walls": [{"start": [0, 0]}]})


# ----------------------------------------------------------------------------- sessions
def test_a_session_seeds_the_crc_and_tells_connections_apart() -> None:
    import struct
    import zlib

    from sonar_env.board.protocol import session_seed

    data = Frame(MessageType.DATA, 3, b"\x01\x00\x00\x00" + bytes(30))
    raw = cobs_decode(encode(data, session=0xDEADBEEF)[1:-1])
    # The seed is the CRC of the nonce's bytes: a firmware feeds them first.
    assert zlib.crc32(raw[:-4], session_seed(0xDEADBEEF)) == zlib.crc32(
        struct.pack("<I", 0xDEADBEEF) + raw[:-4]
    )
    packet = encode(data, session=0xDEADBEEF)[1:-1]
    got = unframe(packet, 0xDEADBEEF)
    assert got == data and got.keyed
    for other in (None, 0xDEADBEEE, 0):
        with pytest.raises(FrameError, match="CRC-32 mismatch"):
            unframe(packet, other)
    # A plain frame in a session: only the types allowed so (READY, HELLO) pass.
    plain = encode(Frame(MessageType.READY, 0, msg.Ready(1, 1, 2).pack()))[1:-1]
    assert not unframe(plain, 7, frozenset({MessageType.READY})).keyed
    with pytest.raises(FrameError, match="another session"):
        unframe(plain, 7)
    dec = FrameDecoder()
    dec.session = 0xDEADBEEF
    old = encode(data, session=0x12345678)
    assert dec.feed(old + encode(data, session=0xDEADBEEF)) == [data] and dec.rejected == 1
    with pytest.raises(ValueError, match="u32"):
        session_seed(1 << 32)


def test_the_emulator_keys_its_replies_to_the_hello_nonce() -> None:
    from sonar_env.board.emulator import EmulatedBoard

    board = EmulatedBoard(noise_free=True)
    assert board.session is None
    reply = board.handle(Frame(MessageType.HELLO, 1, msg.pack_nonce(0xCAFE)))
    assert board.session == 0xCAFE and msg.Hello.unpack(reply[0].payload).protocol_minor == 1
    assert board.handle(Frame(MessageType.HELLO, 2, b""))[0].type == MessageType.HELLO_REPLY
    assert board.session is None  # a 1.0 host: plain CRCs
    err = board.handle(Frame(MessageType.HELLO, 3, b"abc"))[0]
    assert err.type == MessageType.ERROR
    assert msg.ErrorReply.unpack(err.payload).code == msg.ErrorCode.BAD_LENGTH
    board.handle(Frame(MessageType.HELLO, 4, msg.pack_nonce(5)))
    board.reset()
    assert board.session is None  # a reset ends the session


def test_the_emulator_answers_every_frame_and_never_raises() -> None:
    from sonar_env.board.emulator import EmulatedBoard

    board = EmulatedBoard(noise_free=True)
    deep = ("[" * 5000 + "]" * 5000).encode()
    for payload in (deep, b"\xff\xfe", b'{"cylinders": [[true, 1]]}', b"{" * 16000):
        (reply,) = board.handle(Frame(MessageType.SET_SCENE, 9, payload))
        assert reply.type == MessageType.ERROR
        assert msg.ErrorReply.unpack(reply.payload).code == msg.ErrorCode.BAD_SCENE
    rng = np.random.default_rng(3)
    for kind in [*MessageType, 0x07, 0x1F]:
        for size in (0, 1, 3, 8, 9, 24, 200):
            frames = board.handle(Frame(int(kind), 1, rng.bytes(size)))
            assert all(isinstance(f, Frame) for f in frames)


def test_the_wire_examples_in_the_protocol_document_are_what_encode_sends() -> None:
    from pathlib import Path

    doc = (Path(__file__).parents[2] / "docs" / "board-protocol.md").read_text()
    wires = [line.split(":", 1)[1].split() for line in doc.splitlines() if line.startswith("wire:")]
    hello = encode(Frame(MessageType.HELLO, 1, b""))
    ready = encode(Frame(MessageType.READY, 0, msg.Ready(1, 1, 2).pack()))
    assert [bytes.fromhex("".join(w)) for w in wires] == [hello, ready]
    from sonar_env.board.protocol import PROTOCOL_MINOR

    assert doc.splitlines()[0].endswith(f"version 1.{PROTOCOL_MINOR}")
