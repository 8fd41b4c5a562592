"""Ground link through a seeded impairment proxy (loss, delay, reorder,
duplicates): commands still get their ACK with retries, parameter sets
converge, and 10 % loss causes no false ground-station failsafe."""

from __future__ import annotations

import time

import pytest

from ppc_mav.gcs.client import Vehicle as GroundClient
from ppc_mav.mavlink.impair import Impairment, Proxy

from .pair import Pair

pytestmark = pytest.mark.timeout(180)


def through_proxy(pair, imp):
    tool_port = 15550 + pair.instance
    proxy = Proxy(pair.gcs_port, ("127.0.0.1", tool_port), ("127.0.0.1", 18570 + pair.instance), imp).start()
    client = GroundClient.connect(f"udpin:127.0.0.1:{tool_port}", timeout_s=20.0)
    return proxy, client


def test_commands_and_params_survive_loss_delay_reorder_and_duplicates():
    # 10 % loss each way: an attempt fails 19 % of the time, three attempts
    # (the client's default) 0.7 %; the proxy's draws also depend on how much
    # telemetry passes, so the seed fixes the impairment rates, not the outcome
    imp = Impairment(loss=0.1, duplicate=0.2, delay_s=0.02, jitter_s=0.03, seed=11)
    with Pair() as pair:
        proxy, client = through_proxy(pair, imp)
        try:
            for _ in range(3):
                client.arm()
                client.disarm()
            client.set_param("PPC_K1_R", 57.0)
            assert client.get_param("PPC_K1_R") == pytest.approx(57.0)
            client.set_param("PPC_K1_R", 60.0)
        finally:
            client.close()
            proxy.stop()
    c = imp.counts
    print(f"\nimpairment: {c}")
    assert c["dropped"] > 0 and c["duplicated"] > 0


def test_ten_percent_loss_causes_no_false_ground_station_failsafe():
    imp = Impairment(loss=0.1, delay_s=0.01, jitter_s=0.02, seed=5)
    with Pair(extra=[]) as pair:
        proxy, client = through_proxy(pair, imp)
        try:
            client.set_param("NAV_DLL_ACT", 1)  # act on a lost ground station
            client.arm()
            end = time.monotonic() + 12.0  # more than twice COM_DL_LOSS_T (5 s)
            while time.monotonic() < end:
                client.poll(0.5)  # the client sends its GCS heartbeat at 1 Hz while it waits
            texts = " | ".join(client.statustexts)
            assert "ground station lost" not in texts, texts
            assert client.armed
            client.disarm()
        finally:
            client.close()
            proxy.stop()
    assert imp.counts["dropped"] > 0
