"""Network exposure of a served run: every listening socket is on loopback unless a bind says otherwise.

The sockets are read from /proc/net/tcp and /proc/net/tcp6 (matched to this process and its children
through /proc/PID/fd) while the run is held inside its progress callback, so the servers are up.
"""

from __future__ import annotations

import logging
import os
import socket
import sys
from pathlib import Path

import pytest
from inspection_support import inspection_profile, registry_with_fakes
from proc_sockets import Listener, _decode, listeners
from trenchbot.core.profile import validate_profile
from trenchbot.core.runtime import Runtime

pytest.importorskip("rerun", reason="rerun-sdk not installed")
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/net/tcp")

ENV = {"gas": [["CH4", 3.0, 8.0, 0.8]], "hot_spots": [[2.0, 30.0, 0.5]], "depth": True}
MISSION = {"length_m": 4.0, "return_to_start": False}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def served_run(out: Path, view: dict) -> tuple[Runtime, set[Listener]]:
    """A short served mission; the listeners of this process tree, read once the run is under way."""
    registry = registry_with_fakes()
    profile = inspection_profile(ENV, MISSION, duration=6.0)
    profile["observers"]["view"] = {"type": "operator-view", "params": {"flush_every_s": 0.5, **view}}
    runtime = Runtime(validate_profile(profile, registry=registry), registry=registry, output_dir=out)
    seen: set[Listener] = set()

    def progress(elapsed: float, total: float) -> None:
        if not seen:
            seen.update(listeners(os.getpid()))

    runtime.run(progress=progress)
    return runtime, seen


def test_decoding_proc_net_addresses() -> None:
    assert _decode("0100007F:2695") == ("127.0.0.1", 9877)
    assert _decode("00000000:2383") == ("0.0.0.0", 9091)
    assert _decode("00000000000000000000000001000000:2695") == ("::1", 9877)
    assert _decode("0000000000000000FFFF00000100007F:1F90") == ("127.0.0.1", 8080)
    assert not Listener("0.0.0.0", 1, 1).loopback and Listener("::1", 1, 1).loopback


def test_a_served_run_listens_on_loopback_only(tmp_path: Path) -> None:
    grpc, web = free_port(), free_port()
    runtime, seen = served_run(tmp_path, {"grpc_port": grpc, "web_port": web})
    assert runtime.summary.status == "completed", runtime.summary.error
    ports = {listener.port for listener in seen}
    assert {grpc, web} <= ports, seen  # the gRPC server and the web viewer (a child process) were up
    exposed = [listener for listener in seen if not listener.loopback]
    assert exposed == [], f"non-loopback listeners: {exposed}"
    view = runtime.summary.as_dict()["operator_view"]
    assert view["url"].startswith(f"rerun+http://127.0.0.1:{grpc}")
    assert view["web_viewer"] == f"http://127.0.0.1:{web}"
    assert listeners(os.getpid()) == set()  # the run's servers are gone after it
    assert (tmp_path / "inspection" / "operator.rrd").stat().st_size > 10_000


def test_gRPC_only_without_the_web_viewer(tmp_path: Path) -> None:
    grpc, web = free_port(), free_port()
    runtime, seen = served_run(tmp_path, {"grpc_port": grpc, "web_port": web, "web_viewer": False})
    assert {(listener.address, listener.port) for listener in seen} == {("127.0.0.1", grpc)}
    assert runtime.summary.as_dict()["operator_view"]["web_viewer"] is None


def test_a_network_bind_is_explicit_and_warns(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    grpc = free_port()
    with caplog.at_level(logging.WARNING):
        runtime, seen = served_run(tmp_path, {"grpc_port": grpc, "web_viewer": False, "bind": "0.0.0.0"})
    assert runtime.summary.status == "completed"
    assert Listener("0.0.0.0", grpc, os.getpid()) in seen  # what the loopback test would fail on
    assert any("no authentication" in r.getMessage() and "0.0.0.0" in r.getMessage() for r in caplog.records)


def test_a_bind_that_is_not_an_address_is_a_config_error() -> None:
    from trenchbot.core.errors import ConfigError

    registry = registry_with_fakes()
    profile = inspection_profile(ENV, MISSION, duration=1.0)
    profile["observers"]["view"] = {"type": "operator-view", "params": {"bind": "every-interface"}}
    with pytest.raises(ConfigError, match=r"bind.*every-interface.*not an IP address"):
        Runtime(validate_profile(profile, registry=registry), registry=registry).run()


def test_a_busy_port_is_a_warning_and_the_run_records(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with caplog.at_level(logging.WARNING):
            runtime, _ = served_run(tmp_path, {"grpc_port": port, "web_viewer": False})
    assert runtime.summary.status == "completed"
    assert runtime.summary.as_dict()["operator_view"]["url"] is None
    assert any(f"port {port} on 127.0.0.1 is in use" in r.getMessage() for r in caplog.records)
    assert (tmp_path / "inspection" / "operator.rrd").stat().st_size > 10_000
