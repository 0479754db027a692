"""``ramvsnet replay --host`` with an address this machine does not have names ``--host``, not ``--port``."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from ramvsnet.cli import main


def _is_local(address: str) -> bool:
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
            probe.bind((address, 0))
    except OSError:
        return False
    return True


@pytest.mark.parametrize("host", ["10.99.99.99", "192.0.2.77"])  # a private and a documentation address
def test_foreign_host_names_host(tmp_path: Path, capsys: pytest.CaptureFixture[str], host: str) -> None:
    if _is_local(host):
        pytest.skip(f"{host} is an address of this machine")
    capsys.readouterr()
    assert main(["replay", str(tmp_path / "x.rrd"), "--host", host]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"ramvsnet replay: error: --host: cannot listen on '{host}'"), err
    assert "--port" not in err and len(err.strip().splitlines()) == 1
