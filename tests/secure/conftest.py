"""Fixtures of the secured-deployment tests: team directories (`mrta secure init`) and a TLS router."""

from __future__ import annotations

import contextlib

import pytest
import zenoh

from mrta.config import load_scenario
from mrta.secure.layout import init
from mrta.wire.session import free_tcp_port, open_router, zenoh_config


@pytest.fixture(scope="module")
def team(tmp_path_factory):
    """exp1's identities plus a read-only `monitor` the tests observe with."""
    d = tmp_path_factory.mktemp("team") / "team"
    init(d, load_scenario("exp1"), extras=["monitor"])
    return d


@pytest.fixture(scope="module")
def other_team(tmp_path_factory):
    """The same identities issued by another CA."""
    d = tmp_path_factory.mktemp("other") / "team"
    init(d, load_scenario("exp1"))
    return d


def tls_endpoint() -> str:
    return f"tls/127.0.0.1:{free_tcp_port()}"


@contextlib.contextmanager
def tls_router(team_dir):
    """A router with the team's router.json5 (mutual TLS, the ACL) on a free loopback TLS port."""
    ep = tls_endpoint()
    with open_router(ep, config_file=str(team_dir / "router.json5")):
        yield ep


def identity_session(config_file, ep: str) -> zenoh.Session:
    """A client session with an identity file (its connect endpoint replaced by `ep`)."""
    return zenoh.open(zenoh_config(None, [ep], (), str(config_file)))
