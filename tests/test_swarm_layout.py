"""How a swarm is laid out over processes: every vehicle in exactly one
autopilot host, the hosts as even as they can be, one record per vehicle."""

from __future__ import annotations

import pytest

from ppc_mav.launch import child_commands, host_ranges
from sitl.swarm import record_path


@pytest.mark.parametrize(("count", "hosts"), [(1, 2), (2, 2), (3, 2), (16, 2), (32, 3), (5, 8)])
def test_host_ranges_cover_each_instance_once_and_evenly(count, hosts):
    ranges = host_ranges(7, count, hosts)
    covered = [i for first, k in ranges for i in range(first, first + k)]
    assert covered == list(range(7, 7 + count))
    sizes = [k for _, k in ranges]
    assert len(ranges) == min(hosts, count) and max(sizes) - min(sizes) <= 1 and min(sizes) >= 1


def test_swarm_children_carry_the_count_and_a_pair_does_not():
    ap, sim = child_commands("c.toml", 4, ["--duration", "1"], ["--autostart", "mission"], count=3)
    assert ap[ap.index("--instance") :] == ["--instance", "4", "--count", "3", "--autostart", "mission"]
    assert "--count" in sim and sim[-2:] == ["--duration", "1"]
    assert all("--count" not in cmd for cmd in child_commands("c.toml", 4, [], []))


def test_each_vehicle_of_a_swarm_has_its_own_record():
    assert record_path("out/run.npz", 5) == "out/run.sys5.npz"
    assert record_path("run", 12) == "run.sys12.npz"
