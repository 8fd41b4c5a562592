"""Which instance's ports are free: what `ppc-mav sitl` checks before it starts, and
what the benches use to fly beside a pair someone left running."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from ppc_mav.bench_flight import FlightError, free_instance
from ppc_mav.config import load_scenario
from ppc_mav.ports import clash, pair_ports
from ppc_mav.ports import free_instance as first_free

CONFIG = str(Path(__file__).resolve().parents[1] / "configs" / "paper_case1_inverse_law.toml")


def _ports_of():
    ap = load_scenario(CONFIG).autopilot
    return lambda i: pair_ports(ap.for_instance(i))


def _first_all_free(ports_of, start: int) -> int:
    j = start
    while clash(ports_of, j):
        j += 1
    return j


def test_a_held_port_moves_the_bench_to_the_next_free_instance():
    ports_of = _ports_of()
    start = _first_all_free(ports_of, 170)
    held_port = ports_of(start)[2][0]  # the autopilot's SITL link of that instance
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", held_port))
        assert first_free(ports_of, start) == _first_all_free(ports_of, start + 1) > start
        assert free_instance(CONFIG, start) > start
        # a swarm of 3 from below the held instance cannot include it
        assert free_instance(CONFIG, start - 2, count=3) > start
        line = clash(ports_of, start)
        assert f"UDP port {held_port}" in line and "use --instance" in line
    assert first_free(ports_of, start) == start


def test_no_free_instance_is_one_error_naming_the_range(monkeypatch):
    import ppc_mav.ports as ports

    monkeypatch.setattr(ports, "in_use", lambda port, host="127.0.0.1": True)
    with pytest.raises(FlightError, match="no free UDP ports for 2 vehicle"):
        free_instance(CONFIG, 60, count=2)
