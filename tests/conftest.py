"""Vehicles built in-process by the tests write their onboard logs under the test's own tmp folder.

The autopilot's default log folder is ``./log`` (PX4 SITL writes to its
working directory's ``log/``); a test that arms a vehicle would otherwise
leave files in the checkout. The e2e tests' processes choose their folder
with ``--log-dir``.
"""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _onboard_logs_under_tmp(tmp_path, monkeypatch):
    from ppc_mav.autopilot import vehicle

    real = vehicle.FlightLog

    def in_tmp(root, *args, **kwargs):
        return real(tmp_path / "log" if str(root) == "log" else root, *args, **kwargs)

    monkeypatch.setattr(vehicle, "FlightLog", in_tmp)
