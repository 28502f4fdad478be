"""Broker URLs: precedence, TLS options, redaction of passwords."""

from __future__ import annotations

from pathlib import Path

import pytest

from farmcoat.errors import FarmcoatError
from farmcoat.farm import (
    farm_config,
    redact,
)


# -- brokers ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "url, shown",
    [
        ("redis://:hunter2@host:6379/0", "redis://:***@host:6379/0"),
        ("rediss://farm:hunter2@host:6380/1", "rediss://farm:***@host:6380/1"),
        ("redis://host:6379/0?password=hunter2", "redis://host:6379/0?password=***"),
        ("redis://:p@ss@host/0", "redis://:***@host/0"),
        ("redis://host:6379/0", "redis://host:6379/0"),
        ("sqla+sqlite:////tmp/farm/broker.sqlite", "sqla+sqlite:////tmp/farm/broker.sqlite"),
    ],
)
def test_redact(url, shown):
    assert redact(url) == shown


def test_farm_dir_and_broker_precedence(tmp_path, monkeypatch):
    monkeypatch.setenv("FARMCOAT_FARM_DIR", str(tmp_path / "env-farm"))
    monkeypatch.delenv("FARMCOAT_BROKER", raising=False)
    config = farm_config()
    assert config.kind == "sqlite" and config.farm_dir == tmp_path / "env-farm"
    assert config.broker == f"sqla+sqlite:///{tmp_path / 'env-farm' / 'broker.sqlite'}"
    assert config.backend == f"db+sqlite:///{tmp_path / 'env-farm' / 'results.sqlite'}"
    assert farm_config(farm_dir_path=tmp_path / "flag").farm_dir == tmp_path / "flag"
    monkeypatch.setenv("FARMCOAT_BROKER", "redis://:pw@h:6379/2")
    assert farm_config().broker == "redis://:pw@h:6379/2" and farm_config().shown == "redis://:***@h:6379/2"
    assert farm_config("redis://other:6379/0").broker == "redis://other:6379/0"
    monkeypatch.delenv("FARMCOAT_FARM_DIR")
    assert farm_config(None).farm_dir == Path("~/.local/share/farmcoat/farm").expanduser().resolve()


def test_rediss_url_takes_tls_options():
    config = farm_config("rediss://:pw@h:6380/0?ssl_cert_reqs=none&ssl_ca_certs=/ca.pem")
    assert config.broker == "rediss://:pw@h:6380/0"
    assert config.tls == {"ssl_cert_reqs": 0, "ssl_ca_certs": "/ca.pem"}
    assert "ssl_cert_reqs=none" in config.state_url and "ssl_ca_certs=%2Fca.pem" in config.state_url
    assert farm_config("rediss://h/0").tls["ssl_cert_reqs"] == 2  # CERT_REQUIRED unless told otherwise


@pytest.mark.parametrize(
    "url, problem",
    [
        ("amqp://guest:secret@host//", "unsupported broker"),
        ("redis://:secret@host:notaport/0", "not a valid URL"),
        ("redis://:secret@host:6379/zero", "the database must be a number"),
        ("redis:///0", "no host"),
        ("rediss://:secret@host/0?ssl_cert_reqs=maybe", "ssl_cert_reqs must be required, optional or none"),
    ],
)
def test_bad_broker_url_names_the_problem_without_the_password(url, problem):
    with pytest.raises(FarmcoatError, match=problem) as info:
        farm_config(url)
    assert "secret" not in str(info.value) and str(info.value).startswith("--broker: ")


def test_scrub_removes_the_password_from_error_text():
    config = farm_config("redis://:hunter2@h:6379/0")
    assert config.scrub("AUTH hunter2 failed") == "AUTH *** failed"
