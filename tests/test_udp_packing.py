"""Frames packed into datagrams (``ppc_mav.mavlink.udp.packed``): the ground links' MTU
packing and the swarm SITL link's datagrams of several vehicles' states."""

from __future__ import annotations

import pytest

from ppc_mav.mavlink.udp import packed


@pytest.mark.parametrize("limit", [1, 5, 7, 12, 100])
def test_frames_keep_their_order_and_whole_and_no_datagram_passes_the_limit_unless_one_frame_does(limit):
    frames = [bytes([n]) * size for n, size in enumerate([3, 4, 2, 9, 1, 5])]
    out = packed(frames, limit)
    assert b"".join(out) == b"".join(frames)
    for data in out:
        assert len(data) <= limit or data in frames  # only a frame longer than the limit goes over it, alone
    # every cut falls between frames, and a datagram is cut only when the next frame would not fit
    bounds = [sum(map(len, frames[:k])) for k in range(len(frames) + 1)]
    at, starts = 0, []
    for data in out:
        starts.append(at)
        at += len(data)
    assert all(s in bounds for s in starts)
    for a, b in zip(out, out[1:]):
        first_of_next = frames[bounds.index(starts[out.index(b)])]
        assert len(a) + len(first_of_next) > limit


def test_nothing_packs_into_no_datagram():
    assert packed([], 1400) == []
