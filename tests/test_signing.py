"""MAVLink 2 signing: what is accepted, what is rejected, and the lockout the
signature check must come before (pymavlink 2.4.50 updates a stream's
timestamp before it verifies the signature)."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ppc_mav.autopilot.vehicle import Vehicle
from ppc_mav.config import load_scenario
from ppc_mav.mavlink.signing import StreamStore, Verifier, enable_signing, load_key, now_stamp, signature

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))
CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def sender(key=KEY, sysid=255, link_id=0):
    mav = mavlink.MAVLink(None, sysid, 190)
    enable_signing(mav, key, link_id)
    return mav


def heartbeat(mav) -> bytes:
    return bytes(mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav))


def resign(frame: bytes, key: bytes, stamp: int) -> bytes:
    """``frame`` with its timestamp replaced and signed again with ``key``."""
    body = frame[:-12] + stamp.to_bytes(6, "little")
    return body + signature(key, body)


def test_signed_frames_are_accepted_once_each():
    v = Verifier(KEY)
    mav = sender()
    f1, f2 = heartbeat(mav), heartbeat(mav)
    assert v.accept(f1) and v.accept(f2)
    assert not v.accept(f1)  # replayed
    assert v.rejected == {"replay": 1}


@pytest.mark.parametrize(
    "frame,why",
    [
        (
            lambda: bytes(
                mavlink.MAVLink(None, 255, 190).heartbeat_encode(6, 8, 0, 0, 0).pack(mavlink.MAVLink(None, 255, 190))
            ),
            "unsigned",
        ),
        (lambda: heartbeat(sender(OTHER)), "bad_signature"),
        (
            lambda: bytes(
                mavlink.MAVLink(None, 255, 190)
                .heartbeat_encode(6, 8, 0, 0, 0)
                .pack(mavlink.MAVLink(None, 255, 190), force_mavlink1=True)
            ),
            "mavlink1",
        ),
    ],
)
def test_rejections_by_kind(frame, why):
    v = Verifier(KEY)
    assert not v.accept(frame())
    assert v.rejected == {why: 1}


def test_a_forged_far_future_frame_does_not_lock_out_the_real_sender():
    v = Verifier(KEY)
    real = sender()
    assert v.accept(heartbeat(real))
    forged = resign(heartbeat(real), OTHER, now_stamp() + 10**12)  # far future, wrong key
    assert not v.accept(forged)
    assert v.accept(heartbeat(real))  # still accepted: the forgery did not move the stream's clock
    assert v.rejected == {"bad_signature": 1}


def test_old_new_streams_and_table_bound():
    v = Verifier(KEY, max_streams=8)
    stale = resign(heartbeat(sender()), KEY, now_stamp() - 10 * 60 * 100_000)  # 10 min old, new stream
    assert not v.accept(stale) and v.rejected == {"stale_timestamp": 1}
    for sysid in range(1, 50):
        assert v.accept(heartbeat(sender(sysid=sysid)))
    assert len(v.streams) == 8


def test_an_evicted_stream_cannot_replay_its_old_frames():
    v = Verifier(KEY, max_streams=8)
    old = heartbeat(sender())
    assert v.accept(old)
    for sysid in range(1, 20):  # evict the first stream
        assert v.accept(heartbeat(sender(sysid=sysid)))
    assert (255, 190, 0) not in v.streams
    assert not v.accept(old) and v.rejected == {"replay": 1}


def test_the_stream_table_survives_a_restart_in_its_file(tmp_path):
    path = tmp_path / "streams"
    v = Verifier(KEY, store=StreamStore(path))
    captured = heartbeat(sender())
    assert v.accept(captured)
    v.store.close()  # as a killed process leaves it: no fsync, no clean shutdown
    again = Verifier(KEY, store=StreamStore(path))
    assert not again.accept(captured) and again.rejected == {"replay": 1}
    time.sleep(0.001)  # a later timestamp (10 us units)
    assert again.accept(heartbeat(sender()))  # the same stream, later frames
    path.write_bytes(b"garbage")
    with pytest.raises(ValueError, match="not a signing stream file"):
        Verifier(KEY, store=StreamStore(path))


def test_key_file_must_hold_32_bytes(tmp_path):
    good, bad = tmp_path / "k", tmp_path / "short"
    good.write_bytes(KEY)
    bad.write_bytes(b"x" * 31)
    assert load_key(good) == KEY
    with pytest.raises(ValueError, match="32 bytes, this file has 31"):
        load_key(bad)
    with pytest.raises(ValueError, match="cannot read"):
        load_key(tmp_path / "none")


def signing_vehicle(tmp_path) -> Vehicle:
    """A vehicle that requires signing with KEY, with one state from the SITL."""
    keyfile = tmp_path / "key"
    keyfile.write_bytes(KEY)
    s = load_scenario(CONFIGS / "paper_case1_inverse_law.toml")
    s = dataclasses.replace(s, autopilot=dataclasses.replace(s.autopilot, signing_key_file=str(keyfile)))
    v = Vehicle(s, s.autopilot)
    v.on_sim_state(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    return v


def test_vehicle_with_signing_required_ignores_unsigned_and_forged_commands(tmp_path):
    v = signing_vehicle(tmp_path)
    arm = lambda mav: bytes(mav.command_long_encode(v.sysid, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav))
    set_k1 = lambda mav: bytes(mav.param_set_encode(v.sysid, 1, b"PPC_K1_R", 50.0, 9).pack(mav))
    for mav in (mavlink.MAVLink(None, 255, 190), sender(OTHER)):  # unsigned, wrong key
        v.on_ground_datagram("gcs", arm(mav), 0.0)
        v.on_ground_datagram("gcs", set_k1(mav), 0.0)
    assert not v.armed and v.params["PPC_K1_R"] == 60.0
    assert v.codec.verifier.rejected == {"unsigned": 2, "bad_signature": 2}
    # the vehicle's own frames are signed, and never carry the key
    out = b"".join(d for _, d in v.take_outgoing())
    assert KEY not in out
    good = sender()
    v.on_ground_datagram("gcs", arm(good), 0.0)
    assert v.armed
    from ppc_mav.mavlink.frames import split_frames

    check = Verifier(KEY)
    frames = [f for link, d in v.take_outgoing() if link == "gcs" for f in split_frames(d)]
    assert frames and all(check.accept(f) for f in frames)  # the ACK and the rest are signed
    assert all(KEY != p for p in map(str, v.params.values.values()))


def test_rejections_are_reported_by_kind_at_once_when_new_and_counted_in_sys_status(tmp_path):
    from ppc_mav.mavlink.codec import Codec

    v = signing_vehicle(tmp_path)
    reader = Codec(255, 190)

    def texts_after(frame: bytes) -> list[str]:
        v.take_outgoing()
        v.on_ground_datagram("gcs", frame, 0.0)
        return [
            m.text
            for link, d in v.take_outgoing()
            if link == "gcs"
            for m in reader.parse_datagram(d)
            if m.get_type() == "STATUSTEXT"
        ]

    plain = mavlink.MAVLink(None, 255, 190)
    good = sender()
    captured = heartbeat(good)
    assert texts_after(captured) == []
    assert texts_after(heartbeat(plain)) == ["sig rejected: unsigned 1"]
    assert texts_after(heartbeat(plain)) == []  # the same kind again: within 5 s, quiet
    assert texts_after(heartbeat(sender(OTHER))) == ["sig rejected: badsig 1 unsigned 2"]
    assert texts_after(captured) == ["sig rejected: badsig 1 replay 1 unsigned 2"]
    v1 = bytes(plain.heartbeat_encode(6, 8, 0, 0, 0).pack(plain, force_mavlink1=True))
    assert texts_after(v1) == ["sig rejected: badsig 1 replay 1 unsigned 2 v1 1"]
    status = v._sys_status()
    assert (status.errors_comm, status.errors_count1) == (5, 5)


def test_a_long_lived_signer_keeps_its_timestamps_on_the_wall_clock():
    """pymavlink adds one per frame: a vehicle up for long would fall minutes
    behind, and a ground station that starts then (pymavlink's own check: a
    new stream at most a minute behind its clock) would reject everything."""
    from ppc_mav.mavlink.codec import Codec

    vehicle = Codec(1, 1, sign_key=KEY)
    vehicle.mav.signing.timestamp -= 10 * 60 * 100_000  # as if signing had started 10 min ago
    frame = vehicle.encode(vehicle.mav.heartbeat_encode(2, 12, 0, 0, 0))
    assert abs(int.from_bytes(frame[-12:-6], "little") - now_stamp()) < 100_000  # within 1 s
    station = sender()  # a pymavlink station with the key, started now
    assert station.check_signature(bytearray(frame), 1, 1)
    later = vehicle.encode(vehicle.mav.heartbeat_encode(2, 12, 0, 0, 0))
    assert int.from_bytes(later[-12:-6], "little") > int.from_bytes(frame[-12:-6], "little")
