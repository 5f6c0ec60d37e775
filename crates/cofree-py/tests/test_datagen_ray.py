"""`cofree-datagen --ray`: the trajectories as Ray tasks on a cluster reached by its address
(a local head with two CPUs, started with `ray start` as a user starts one) give the same
data set, byte for byte, as the local run."""

import json
import logging
import os
import secrets
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from cofree import datagen

ray = pytest.importorskip("ray", reason="the Ray extra (scripts/setup.sh --ray) is not installed")

RAY = Path(sys.executable).with_name("ray")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster():
    if Path("/tmp/ray/ray_current_cluster").exists():
        pytest.skip("a Ray cluster already runs on this machine; `ray stop` would stop it too")
    port = _free_port()
    # Ray authenticates every client by the cluster's token (its default since 2.61): the
    # head, its workers and the driver share it, as every node of a real cluster does
    token = secrets.token_hex(32)
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", RAY_AUTH_TOKEN=token)
    cmd = [str(RAY), "start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}", "--num-cpus=2"]
    cmd += ["--include-dashboard=false", "--disable-usage-stats"]
    subprocess.run(cmd, check=True, env=env, capture_output=True, timeout=180)
    old = os.environ.get("RAY_AUTH_TOKEN")
    os.environ["RAY_AUTH_TOKEN"] = token
    try:
        yield f"127.0.0.1:{port}"
    finally:
        if old is None:
            os.environ.pop("RAY_AUTH_TOKEN", None)
        else:
            os.environ["RAY_AUTH_TOKEN"] = old
        subprocess.run([str(RAY), "stop", "--force"], check=False, env=env, capture_output=True, timeout=120)


def test_ray_cluster_gives_the_local_run_bytes(cluster, tmp_path, caplog):
    local = datagen.generate(tmp_path / "local", samples=1500, seed=3, progress=False, workers=1)
    with caplog.at_level(logging.INFO, logger="cofree.datagen"):
        on_ray = datagen.generate(tmp_path / "ray", samples=1500, seed=3, progress=False, ray_address=cluster)
    assert f"Ray tasks on {cluster}: 2 CPUs, 2 at once" in caplog.text
    assert on_ray["files"] == local["files"]
    assert on_ray["manifest_sha256"] == local["manifest_sha256"]
    assert on_ray["trajectories"] == local["trajectories"]
    assert not ray.is_initialized()  # the driver let go of the cluster


def test_the_cli_takes_a_cluster_address(cluster, tmp_path):
    out = tmp_path / "cli"
    cli = [sys.executable, "-m", "cofree.datagen", "--out", str(out), "--samples", "400", "--seed", "5"]
    r = subprocess.run(
        [*cli, "--ray", cluster, "--no-progress"], check=False, capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 0, r.stderr
    assert Path(r.stdout.strip().splitlines()[-1]) == out / "manifest.json"
    ref = datagen.generate(tmp_path / "ref", samples=400, seed=5, progress=False, workers=1)
    assert json.loads((out / "manifest.json").read_text())["files"] == ref["files"]


def test_an_unreachable_or_malformed_address_is_a_clear_error(tmp_path, capsys):
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    args = ["--out", str(tmp_path / "x"), "--samples", "100", "--no-progress", "--ray"]
    assert datagen.main([*args, f"127.0.0.1:{port}"]) == 2
    assert f"no Ray cluster at '127.0.0.1:{port}'" in capsys.readouterr().err
    assert datagen.main([*args, "head-without-port"]) == 2
    assert "expected host:port, auto or local" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
