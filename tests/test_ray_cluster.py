"""Ray as the distributed engine: a real two-node cluster on the loopback address.

``ray start`` brings up a head and one more worker node (one CPU each); the
same evaluation run through them and through the local process gives the same
per-episode rows. Only the latency columns, which are measurements of this
machine's time, may differ.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from armreflex.app.evaluate import evaluate

pytest.importorskip("ray")
RAY = str(Path(sys.executable).with_name("ray"))
MEASURED = {"latency_mean_ms", "latency_p99_ms", "latency_max_ms"}
RAY_ENV = {"RAY_USAGE_STATS_ENABLED": "0", "RAY_AUTH_MODE": "disabled"}
"""A loopback test cluster: no usage report, and no token auth (a token file that an earlier
local ``ray.init`` left in ``~/.ray`` must not switch the head to token mode)."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray(*args: str, tries: int = 1) -> None:
    env = {**os.environ, **RAY_ENV}
    for attempt in range(tries):
        done = subprocess.run([RAY, *args], env=env, capture_output=True, text=True, timeout=180)
        if done.returncode == 0:
            return
        time.sleep(5.0 * (attempt + 1))  # a loaded head can take a while to serve its GCS
    raise AssertionError(f"ray {' '.join(args)} failed: {done.stderr[-2000:]}")


@pytest.fixture(scope="module")
def cluster():
    saved = {k: os.environ.get(k) for k in RAY_ENV}
    os.environ.update(RAY_ENV)  # the driver (this process) too
    port = _free_port()
    address = f"127.0.0.1:{port}"
    try:
        _ray("start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}",
             "--num-cpus=1", "--include-dashboard=false", "--disable-usage-stats")
        _ray("start", f"--address={address}", "--node-ip-address=127.0.0.1", "--num-cpus=1",
             "--disable-usage-stats", tries=3)
        yield address
    finally:
        from armreflex.common.distributed import shutdown

        shutdown()
        subprocess.run([RAY, "stop", "--force"], capture_output=True, timeout=120)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _rows(summary: dict) -> list[dict]:
    return [{k: v for k, v in row.items() if k not in MEASURED} for row in summary["per_episode"]]


def test_cluster_rows_match_the_local_run(cluster):
    import ray

    kwargs = {"episodes": 6, "seed": 2000, "backend": "fixed", "progress": False}
    local = evaluate("astar-apf", "dynamic", **kwargs)
    remote = evaluate("astar-apf", "dynamic", ray_address=cluster, **kwargs)
    assert len(ray.nodes()) == 2 and all(n["Alive"] for n in ray.nodes())
    assert [r["seed"] for r in remote["per_episode"]] == list(range(2000, 2006))
    assert _rows(remote) == _rows(local)
    assert remote["engine"] == "ray" and local["engine"] == "local x1"
