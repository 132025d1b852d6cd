"""A campaign on a real Dask distributed cluster (``distributed.LocalCluster`` over TCP, the extra
``gameflight[cluster]``) writes the same rows as the local run; an unreachable scheduler is a link error."""

from __future__ import annotations

import pytest

from conftest import run_gameflight
from gameflight.errors import LinkError
from gameflight.services.campaign import run_campaign
from support.campaign_files import write_campaign

distributed = pytest.importorskip("distributed")


def test_local_cluster_rows_equal_the_local_rows(tmp_path):
    path = write_campaign(tmp_path, flights=4, controllers=("game", "geometric"), batch_size=3)
    local = run_campaign(path, output=tmp_path / "local", workers=1, figures=False)
    # two workers in this process (threads), spoken to over real TCP as a remote cluster is
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, protocol="tcp", dashboard_address=None
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://")
        remote = run_campaign(path, output=tmp_path / "dask", scheduler=cluster.scheduler_address, figures=False)
    assert remote.where == f"the Dask cluster at {cluster.scheduler_address}"
    assert remote.flown == local.flown == 8
    assert remote.csv_path.read_bytes() == local.csv_path.read_bytes()


def test_unreachable_scheduler_is_a_link_error_exit_3(tmp_path):
    path = write_campaign(tmp_path, flights=1, controllers=("game",))
    with pytest.raises(LinkError, match="cannot reach the Dask scheduler"):
        run_campaign(path, output=tmp_path / "x", scheduler="tcp://127.0.0.1:9", figures=False, connect_timeout_s=2)
    # (--connect-timeout 0.5 bounds the tries; a port nobody listens on is refused at once, and said so: the Dask
    # handshake comes first, tests/test_safety_hostile.py has the silent server that needs the timeout)
    r = run_gameflight(
        "campaign",
        path,
        "-o",
        tmp_path / "y",
        "--connect-timeout",
        "0.5",
        env={"GAMEFLIGHT_SCHEDULER": "tcp://127.0.0.1:9"},
    )
    assert r.returncode == 3, r.stderr
    assert "cannot reach the Dask scheduler tcp://127.0.0.1:9: Connection refused" in " ".join(r.stderr.split())
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
