"""Bus credentials: from the environment or a file, and never written back (config.toml, repr, recordings)."""
from __future__ import annotations

import logging

import pytest

from blightscout.config import load_config
from blightscout.config_loader import ConfigError
from bus.rendezvous import warn_if_exposed
from bus.session import AuthConfig, BusConfig

SECRET = "s3cret-Pa55"


def test_credentials_come_from_config_then_environment_then_file(tmp_path, monkeypatch):
    pw_file = tmp_path / "bus.pw"
    pw_file.write_text("from-file\n")
    monkeypatch.delenv("BLIGHTSCOUT_BUS_USER", raising=False)
    monkeypatch.delenv("BLIGHTSCOUT_BUS_PASSWORD", raising=False)
    assert AuthConfig(user="u", password_file=str(pw_file)).credentials() == ("u", "from-file")
    monkeypatch.setenv("BLIGHTSCOUT_BUS_USER", "envuser")
    monkeypatch.setenv("BLIGHTSCOUT_BUS_PASSWORD", "from-env")
    assert AuthConfig(password_file=str(pw_file)).credentials() == ("envuser", "from-env")
    assert AuthConfig(user="u", password="given").credentials() == ("u", "given")
    assert AuthConfig().configured
    with pytest.raises(ConfigError, match=r"\[bus\].*password_file: cannot read"):
        load_config(None, {"bus": {"auth": {"password_file": str(tmp_path / "missing")}}})


def test_a_password_given_in_config_works_but_is_never_written_back(tmp_path):
    cfg_file = tmp_path / "field.toml"
    cfg_file.write_text(f'[bus]\nhub = "tcp/127.0.0.1:7447"\n[bus.auth]\nuser = "planner"\npassword = "{SECRET}"\n')
    cfg = load_config(cfg_file, {"bus": {"auth": {"password": SECRET + "-cli"}}})
    assert cfg.bus.auth.credentials() == ("planner", SECRET + "-cli")
    text = cfg.to_toml()
    assert SECRET not in text and "password =" not in text and 'user = "planner"' in text
    assert SECRET not in repr(cfg.bus) and SECRET not in repr(cfg.bus.auth)
    # the written config loads again (the password then comes from the environment or the file)
    (tmp_path / "resolved.toml").write_text(text)
    assert load_config(tmp_path / "resolved.toml").bus.auth.user == "planner"


def test_a_bus_reachable_from_other_hosts_without_authentication_is_warned_about(caplog, monkeypatch):
    monkeypatch.delenv("BLIGHTSCOUT_BUS_USER", raising=False)
    with caplog.at_level(logging.WARNING, logger="bus.rendezvous"):
        assert not warn_if_exposed(BusConfig(hub="tcp/127.0.0.1:7447"))
        assert warn_if_exposed(BusConfig(hub="tcp/192.0.2.10:7448"))
        assert not warn_if_exposed(BusConfig(hub="tcp/192.0.2.10:7448",
                                             auth=AuthConfig(user="planner", password="x")))
    warned = [r.getMessage() for r in caplog.records]
    assert len(warned) == 1 and "192.0.2.10:7448" in warned[0] and "without authentication" in warned[0]
