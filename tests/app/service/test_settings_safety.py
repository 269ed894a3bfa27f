"""Settings that would expose the simulated rig's channel (no access control, obeys
``shutdown``) beyond this machine are refused, naming the field."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from app.service.settings import Settings


@pytest.mark.parametrize("host", ["0.0.0.0", "10.0.0.5", "rig.example", "::"])
def test_a_rig_host_off_loopback_is_refused_naming_the_field(host, monkeypatch):
    with pytest.raises(ValidationError, match=rf"rig_host '{host}' is not a loopback address"):
        Settings(_env_file=None, rig_host=host)
    monkeypatch.setenv("PICKPOINT_RIG_HOST", host)
    with pytest.raises(ValidationError, match="rig channel has no access control"):
        Settings(_env_file=None)


@pytest.mark.parametrize("host", [None, "127.0.0.1", "127.0.0.94", "localhost", "::1"])
def test_a_loopback_rig_host_is_accepted(host):
    assert Settings(_env_file=None, rig_host=host).rig_host == host
