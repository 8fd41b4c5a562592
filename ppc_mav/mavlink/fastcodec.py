"""Struct-level MAVLink 2 for the lockstep link's messages.

Every control step the SITL sends ATTITUDE and SYSTEM_TIME (and, for the
quadrotor, LOCAL_POSITION_NED) and the autopilot answers with
HIL_ACTUATOR_CONTROLS; the quadrotor's state datagram also carries the GNSS
(HIL_GPS) and barometer (HIL_SENSOR) samples at their rates. pymavlink spends 4-5 us encoding and 5-10 us decoding
each of these frames in Python object machinery; :class:`LockstepCodec` does
the same framing with one ``struct`` call and one CRC call per frame.

What it must do exactly as pymavlink (``tests/test_fastcodec.py`` compares
the two on random fields and on damaged frames):

* Encoding: the MAVLink 2 header (magic 0xFD, length, incompat 0, compat 0,
  sequence, system, component, 24-bit message id), the payload in the
  dialect's wire order with MAVLink 2's trailing zero bytes removed (at least
  one byte kept), and the CRC-16/MCRF4XX (X.25) of everything after the magic
  plus the message's ``crc_extra``. The sequence number is the wrapped
  :class:`~ppc_mav.mavlink.codec.Codec`'s, so frames from both interleave
  in order. Field orders, struct formats and ``crc_extra`` come from
  pymavlink's generated dialect, not from this file.
* Decoding: a datagram is decoded here only when it is nothing but whole,
  unsigned MAVLink 2 frames of these six messages with incompat flags 0 and
  good CRCs; pymavlink accepts each such frame (compat flags are ignored by
  both), zero-extends a short payload and ignores bytes beyond the message's
  size, and so does this. Any other datagram -- another message, a v1 frame,
  a signed frame, an unknown incompat flag, a bad CRC or length, garbage, a
  truncated frame -- goes whole through :meth:`Codec.parse_datagram`, so its
  counters and rejection rules (and its reset of the parser at each datagram)
  apply unchanged. A codec with a signature verifier decodes everything
  there: the fast path checks no signatures.

Decoded lockstep messages are :class:`Frame` tuples, not pymavlink objects:
building those costs more than the decoding.

The SITL's ground truth (:data:`CARRIED`: HIL_STATE_QUATERNION and
DEBUG_FLOAT_ARRAY, at the truth rate, in datagrams of their own) is framed
here too, and checked by the same rules when it arrives, but not decoded: the
autopilot passes those datagrams on whole, and needs to know only that
pymavlink would take every frame in them and from whom they come.
"""

from __future__ import annotations

import struct
from operator import attrgetter, itemgetter
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink

from .codec import Codec

try:  # the CRC pymavlink itself uses when fastcrc is installed (a dependency)
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx
except ImportError:  # pragma: no cover - fastcrc is a declared dependency
    _mcrf4xx = None

ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
SYSTEM_TIME = mavlink.MAVLINK_MSG_ID_SYSTEM_TIME
LOCAL_POSITION_NED = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
HIL_ACTUATOR_CONTROLS = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
HIL_GPS = mavlink.MAVLINK_MSG_ID_HIL_GPS
HIL_SENSOR = mavlink.MAVLINK_MSG_ID_HIL_SENSOR

MAGIC_V2 = mavlink.PROTOCOL_MARKER_V2
HEADER_LEN = mavlink.HEADER_LEN_V2  # 10 bytes, magic included
CRC_LEN = 2
_HEADER = struct.Struct("<BBBBBBHB")  # the v2 header after the magic byte, as pymavlink packs it
#: the whole v2 header as read: magic, length, incompat, compat, seq, system, component, message id (16 + 8 bits)
_HEADER_IN = struct.Struct("<B" + _HEADER.format.removeprefix("<"))
_CRC = struct.Struct("<H")


class Frame(NamedTuple):
    """One decoded lockstep message.

    ``fields`` are in the dialect's field order (``fieldnames``, the order of
    pymavlink's ``*_encode`` arguments and of the MAVLink XML), arrays as
    tuples; e.g. ATTITUDE: (time_boot_ms, roll, pitch, yaw, rollspeed,
    pitchspeed, yawspeed).
    """

    msgid: int
    src_system: int
    src_component: int
    fields: tuple


#: a Frame from its four values, without the NamedTuple constructor's Python-level call (decoding, per frame)
_new_frame = tuple.__new__


class _Spec:
    """Layout of one message, read from its pymavlink class."""

    def __init__(self, cls, decoded: bool = True):
        if decoded and any(t.startswith("char") for t in cls.fieldtypes):  # pymavlink strips their NULs: not here
            raise ValueError(f"{cls.msgname}: messages with char fields are not decoded here")
        #: False: frames of this kind are checked and framed here, never unpacked (``Frame.fields`` None)
        self.decoded = decoded
        self.msgid = cls.id
        self.id_low, self.id_high = cls.id & 0xFFFF, cls.id >> 16  # the header's two id fields
        self.name = cls.msgname
        self.crc_extra = bytes([cls.crc_extra])
        self.struct = cls.unpacker
        self.size = cls.unpacker.size
        self.zeros = bytes(self.size)
        # pymavlink's decode: field i of ``fieldnames`` is wire field
        # orders[i], which starts at sum(lengths[:orders[i]]) in the unpacked
        # tuple and spans lengths[orders[i]] values.
        self.slices = []
        for i in range(len(cls.fieldnames)):
            order = cls.orders[i]
            start = sum(cls.lengths[:order])
            self.slices.append((start, cls.lengths[order]))
        self.identity = all(n == 1 for n in cls.lengths) and list(cls.orders) == list(range(len(cls.orders)))
        if decoded:
            if len(self.slices) < 2:  # itemgetter of one item returns it bare, not in a tuple
                raise ValueError(f"{cls.msgname}: a message of one field needs its own decoding here")
            self._getter = itemgetter(*[a if n == 1 else slice(a, a + n) for a, n in self.slices])
        # encoding: wire field j is argument fieldnames.index(ordered_fieldnames[j])
        self.wire = [(cls.fieldnames.index(name), cls.lengths[j] > 1) for j, name in enumerate(cls.ordered_fieldnames)]
        self.encoder = getattr(mavlink.MAVLink, f"{cls.msgname.lower()}_encode")
        # a message object's fields as its pack() reads them: char fields from the raw bytes
        # it was given, an array field's first lengths[j] items (the argument may be longer)
        names = [f"_{n}_raw" if t.startswith("char") else n for n, t in zip(cls.fieldnames, cls.fieldtypes)]
        self._attributes = attrgetter(*names) if len(names) > 1 else (lambda msg, name=names[0]: (getattr(msg, name),))
        self._arrays = [(index, cls.lengths[j]) for j, (index, is_array) in enumerate(self.wire) if is_array]

    def fields(self, values: tuple) -> tuple:
        """The unpacked wire values in ``fieldnames`` order, arrays as tuples."""
        return values if self.identity else self._getter(values)

    def wire_values(self, args: tuple) -> tuple:
        """``*_encode`` arguments in wire order, arrays spread out, for ``struct``."""
        if self.identity:
            return args
        out = []
        for index, is_array in self.wire:
            if is_array:
                out.extend(args[index])
            else:
                out.append(args[index])
        return tuple(out)

    def message_wire_values(self, msg) -> tuple:
        """A pymavlink message object's fields in wire order, arrays spread out, for ``struct``."""
        args = self._attributes(msg)
        if self._arrays:
            args = list(args)
            for index, n in self._arrays:
                args[index] = args[index][:n]
        return self.wire_values(args)


_BY_CLASS: dict = {}  # the layouts of the message classes encoded so far (encode_message)


def _spec_of(cls) -> _Spec:
    spec = _BY_CLASS[cls] = _Spec(cls, decoded=False)
    return spec


SPECS = {
    s.msgid: s
    for s in map(
        _Spec,
        (
            mavlink.MAVLink_attitude_message,
            mavlink.MAVLink_system_time_message,
            mavlink.MAVLink_local_position_ned_message,
            mavlink.MAVLink_hil_actuator_controls_message,
            mavlink.MAVLink_hil_gps_message,
            mavlink.MAVLink_hil_sensor_message,
        ),
    )
}
#: The SITL's ground truth (HIL_STATE_QUATERNION and DEBUG_FLOAT_ARRAY 'TRUTH', in datagrams of
#: their own), which the autopilot passes on whole: checked and framed here, never decoded.
CARRIED = {
    s.msgid: s
    for s in (
        _Spec(cls, decoded=False)
        for cls in (mavlink.MAVLink_hil_state_quaternion_message, mavlink.MAVLink_debug_float_array_message)
    )
}
_SPEC_ATT, _SPEC_TIME = SPECS[ATTITUDE], SPECS[SYSTEM_TIME]
_SPEC_POS, _SPEC_HIL = SPECS[LOCAL_POSITION_NED], SPECS[HIL_ACTUATOR_CONTROLS]
_SPEC_GPS, _SPEC_SENSOR = SPECS[HIL_GPS], SPECS[HIL_SENSOR]


class LockstepCodec:
    """Fast encode/decode of the lockstep messages around a :class:`Codec`.

    ``fast_frames`` counts the frames decoded here, ``fallback_datagrams``
    the datagrams handed to ``codec.parse_datagram``; ``codec.rejected`` keeps
    counting what that rejects.
    """

    def __init__(self, codec: Codec):
        self.codec = codec
        self.fast_frames = 0
        self.fallback_datagrams = 0
        # MAV_IGNORE_CRC makes pymavlink accept bad CRCs; this path would not
        self._decode_fast = _mcrf4xx is not None and not mavlink.MAVLINK_IGNORE_CRC

    @property
    def rejected(self):
        return self.codec.rejected

    # ------------------------------------------------------------------ encode
    def _encode(self, spec: _Spec, args: tuple) -> bytes:
        mav = self.codec.mav
        if mav.signing.sign_outgoing or _mcrf4xx is None:
            return self.codec.encode(spec.encoder(mav, *args))
        return self._frame(mav, spec, spec.struct.pack(*(args if spec.identity else spec.wire_values(args))))

    def encode_message(self, msg) -> bytes:
        """Any pymavlink message object, as ``codec.encode(msg)`` frames it (byte for byte), without
        pymavlink's packing machinery when the codec does not sign."""
        mav = self.codec.mav
        if mav.signing.sign_outgoing or _mcrf4xx is None:
            return self.codec.encode(msg)
        spec = _BY_CLASS.get(type(msg)) or _spec_of(type(msg))
        return self._frame(mav, spec, spec.struct.pack(*spec.message_wire_values(msg)))

    def _frame(self, mav, spec: _Spec, payload: bytes) -> bytes:
        """The MAVLink 2 frame of ``payload`` (a message of kind ``spec``), next sequence number."""
        if payload[-1] == 0:  # MAVLink 2 drops trailing zeros, keeping at least one byte
            payload = payload.rstrip(b"\x00") or payload[:1]
        seq = mav.seq
        body = (
            _HEADER.pack(len(payload), 0, 0, seq, mav.srcSystem, mav.srcComponent, spec.id_low, spec.id_high) + payload
        )
        mav.seq = (seq + 1) % 256
        return b"\xfd" + body + _CRC.pack(_mcrf4xx(body + spec.crc_extra))

    def encode_attitude(self, time_boot_ms, roll, pitch, yaw, rollspeed, pitchspeed, yawspeed) -> bytes:
        """ATTITUDE (30): ms, rad, rad/s; arguments as pymavlink's ``attitude_encode``."""
        return self._encode(_SPEC_ATT, (time_boot_ms, roll, pitch, yaw, rollspeed, pitchspeed, yawspeed))

    def encode_system_time(self, time_unix_usec, time_boot_ms) -> bytes:
        """SYSTEM_TIME (2): us, ms."""
        return self._encode(_SPEC_TIME, (time_unix_usec, time_boot_ms))

    def encode_local_position_ned(self, time_boot_ms, x, y, z, vx, vy, vz) -> bytes:
        """LOCAL_POSITION_NED (32): ms, m, m/s."""
        return self._encode(_SPEC_POS, (time_boot_ms, x, y, z, vx, vy, vz))

    def encode_hil_actuator_controls(self, time_usec, controls, mode, flags) -> bytes:
        """HIL_ACTUATOR_CONTROLS (93): us, 16 controls, MAV_MODE_FLAG bits, flags."""
        if len(controls) != 16:
            raise ValueError(f"HIL_ACTUATOR_CONTROLS.controls: needs 16 values, got {len(controls)}")
        return self._encode(_SPEC_HIL, (time_usec, controls, mode, flags))

    def encode_hil_gps(
        self, time_usec, fix_type, lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, satellites_visible, id=0, yaw=0
    ) -> bytes:
        """HIL_GPS (113): the SITL's GNSS fix; scalings in :func:`ppc_mav.mavlink.wire.hil_gps_args`."""
        args = (time_usec, fix_type, lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, satellites_visible, id, yaw)
        return self._encode(_SPEC_GPS, args)

    def encode_hil_sensor(
        self,
        time_usec,
        xacc,
        yacc,
        zacc,
        xgyro,
        ygyro,
        zgyro,
        xmag,
        ymag,
        zmag,
        abs_pressure,
        diff_pressure,
        pressure_alt,
        temperature,
        fields_updated,
        id=0,
    ) -> bytes:
        """HIL_SENSOR (107): the SITL's barometer (see :data:`ppc_mav.mavlink.wire.HIL_SENSOR_BARO`)."""
        args = (time_usec, xacc, yacc, zacc, xgyro, ygyro, zgyro, xmag, ymag, zmag)
        args += (abs_pressure, diff_pressure, pressure_alt, temperature, fields_updated, id)
        return self._encode(_SPEC_SENSOR, args)

    def encode_carried(self, msgid: int, *args) -> bytes:
        """A :data:`CARRIED` kind (the SITL's truth), ``args`` as pymavlink's
        ``*_encode`` of that message takes them."""
        return self._encode(CARRIED[msgid], args)

    # ------------------------------------------------------------------ decode
    def decode_fast(self, data, table: dict = SPECS) -> list[Frame] | None:
        """The datagram's frames if it is nothing but good frames of the kinds
        in ``table`` (the lockstep ones by default; see the module
        docstring), else None; a kind that is not ``decoded`` comes with
        ``fields`` None. Counts nothing."""
        if not self._decode_fast or self.codec.verifier is not None:
            return None
        frames = []
        i, end = 0, len(data)
        header, crc16, make = _HEADER_IN.unpack_from, _CRC.unpack_from, _new_frame
        while i < end:
            if i + HEADER_LEN > end:
                return None
            magic, plen, incompat, _, _, system, component, id_low, id_high = header(data, i)
            if magic != MAGIC_V2 or incompat != 0:
                return None
            stop = i + HEADER_LEN + plen + CRC_LEN
            if stop > end:
                return None
            spec = table.get(id_low | id_high << 16)
            if spec is None:
                return None
            crc_at = stop - CRC_LEN
            if _mcrf4xx(data[i + 1 : crc_at] + spec.crc_extra) != crc16(data, crc_at)[0]:
                return None
            if spec.decoded:
                start = i + HEADER_LEN
                if plen >= spec.size:
                    values = spec.struct.unpack_from(data, start)
                else:
                    values = spec.struct.unpack(data[start:crc_at] + spec.zeros[plen:])
                fields = values if spec.identity else spec._getter(values)  # spec.fields, inlined
                frames.append(make(Frame, (spec.msgid, system, component, fields)))
            else:
                frames.append(make(Frame, (spec.msgid, system, component, None)))
            i = stop
        return frames

    def parse_datagram(self, data, carried: dict | None = None) -> tuple[list[Frame], list]:
        """(lockstep frames, other pymavlink messages) of one datagram.

        The fast path gives frames only; a datagram it does not take goes
        through ``codec.parse_datagram``, whose lockstep messages are
        converted to frames (so callers see one form) and whose other
        messages come back as they are. With ``carried`` (:data:`CARRIED`),
        a datagram of nothing but good frames of those kinds comes back as
        their frames, ``fields`` None: what pymavlink would accept of it, not decoded.
        """
        frames = self.decode_fast(data)
        if frames is not None and frames:
            self.fast_frames += len(frames)
            return frames, []
        if carried is not None:
            frames = self.decode_fast(data, carried)
            if frames:
                return frames, []
        self.fallback_datagrams += 1
        frames, others = [], []
        for m in self.codec.parse_datagram(data):
            spec = SPECS.get(m.get_msgId())
            if spec is None:
                others.append(m)
            else:
                frames.append(frame_of(m))
        return frames, others


_SIGNATURE_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
_IFLAG_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED


def by_system(data: bytes) -> list[tuple[int, bytes]] | None:
    """A datagram of MAVLink 2 frames cut where the sending system changes:
    ``(system id, bytes)`` of each run of consecutive frames, in order; a
    datagram from one system comes back whole, not copied. None when it is
    not a series of whole v2 frames (a v1 frame, garbage, a truncated
    frame): the caller takes it whole, and its own parser judges it. Only
    the headers' lengths are read here; CRCs and signatures are the
    receiver's to check. The swarm's SITL link carries the states (and
    answers) of several vehicles in one datagram this way."""
    runs: list[tuple[int, bytes]] = []
    i, end, start, current = 0, len(data), 0, -1
    while i < end:
        if i + HEADER_LEN > end or data[i] != MAGIC_V2:
            return None
        system = data[i + 5]
        stop = i + HEADER_LEN + data[i + 1] + CRC_LEN + (_SIGNATURE_LEN if data[i + 2] & _IFLAG_SIGNED else 0)
        if stop > end:
            return None
        if system != current:
            if current >= 0:
                runs.append((current, data[start:i]))
            start, current = i, system
        i = stop
    if current < 0:
        return None
    runs.append((current, data if start == 0 else data[start:]))
    return runs


def as_carried(msgid: int, *args) -> tuple:
    """The fields a peer decodes from a lockstep message sent with ``args``
    (``*_encode`` order): each value packed to its wire type as the encoder
    packs it (a float field to float32, ...) and read back, in ``fieldnames``
    order. What the other process sees of a float64 value, without a socket."""
    spec = SPECS[msgid]
    return spec.fields(spec.struct.unpack(spec.struct.pack(*spec.wire_values(args))))


def frame_of(msg) -> Frame:
    """A pymavlink message of one of the lockstep kinds as a :class:`Frame`."""
    fields = tuple(
        tuple(v) if isinstance(v, (list, tuple)) else v for v in (getattr(msg, name) for name in msg.fieldnames)
    )
    return Frame(msg.get_msgId(), msg.get_srcSystem(), msg.get_srcComponent(), fields)
