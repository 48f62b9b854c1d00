"""Ray as the distributed engine: a real two-node cluster on the loopback address.

``ray start`` brings up a head and one more worker node (one CPU each); the
same evaluation run through them (``armreflex eval --ray ADDRESS``, as a user
would) and through the local process gives the same per-episode rows. Only the
latency columns, which are measurements of this machine's time, may differ.

Every Ray process here (head, worker node, the driver) is a subprocess with an
environment this test sets: Ray reads its authentication mode once per
process, so a ``RAY_AUTH_MODE`` or token in the caller's environment or home
must not decide whether the driver can reach the test cluster.
"""

from __future__ import annotations

import json
import os
import secrets
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from armreflex.app.evaluate import evaluate

pytest.importorskip("ray")
BIN = Path(sys.executable).parent
MEASURED = {"latency_mean_ms", "latency_p99_ms", "latency_max_ms"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run(env: dict[str, str], *argv: str, tries: int = 1) -> str:
    for attempt in range(tries):
        done = subprocess.run(list(argv), env=env, capture_output=True, text=True, timeout=300)
        if done.returncode == 0:
            return done.stdout
        if attempt + 1 < tries:  # a loaded head can take a while to serve its GCS
            subprocess.run(["sleep", str(5 * (attempt + 1))], check=False)
    raise AssertionError(f"{' '.join(argv)} failed ({done.returncode}): {done.stderr[-2000:]}")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A head and a worker node with token authentication and a fresh token."""
    home = tmp_path_factory.mktemp("ray-home")
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
    env.update(HOME=str(home), RAY_USAGE_STATS_ENABLED="0", RAY_AUTH_MODE="token",
               RAY_AUTH_TOKEN=secrets.token_hex(32))
    port = _free_port()
    address = f"127.0.0.1:{port}"
    ray = str(BIN / "ray")
    try:
        _run(env, ray, "start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}",
             "--num-cpus=1", "--include-dashboard=false", "--disable-usage-stats")
        _run(env, ray, "start", f"--address={address}", "--node-ip-address=127.0.0.1",
             "--num-cpus=1", "--disable-usage-stats", tries=3)
        yield address, env
    finally:
        subprocess.run([ray, "stop", "--force"], env=env, capture_output=True, timeout=120)


def _rows(summary: dict) -> list[dict]:
    return [{k: v for k, v in row.items() if k not in MEASURED} for row in summary["per_episode"]]


def test_cluster_rows_match_the_local_run(cluster, tmp_path):
    address, env = cluster
    nodes = _run(env, sys.executable, "-c",
                 f"import ray; ray.init(address={address!r}, log_to_driver=False); "
                 "print(sum(n['Alive'] for n in ray.nodes()))")
    assert nodes.strip().splitlines()[-1] == "2"

    out = tmp_path / "remote.json"
    _run(env, str(BIN / "armreflex"), "eval", "--planner", "astar-apf", "--scene", "dynamic",
         "--episodes", "6", "--seed", "2000", "--backend", "fixed", "--quiet",
         "--ray", address, "--json", str(out))
    remote = json.loads(out.read_text())
    local = evaluate("astar-apf", "dynamic", episodes=6, seed=2000, backend="fixed",
                     progress=False)
    assert [r["seed"] for r in remote["per_episode"]] == list(range(2000, 2006))
    assert _rows(remote) == _rows(local)
    assert remote["engine"] == "ray" and local["engine"] == "local x1"


def test_a_cluster_that_refuses_the_driver_is_a_one_line_error(cluster, tmp_path):
    """A driver without the cluster's token gets exit 2 and one line naming --ray."""
    address, env = cluster
    wrong = {**env, "RAY_AUTH_TOKEN": secrets.token_hex(32)}
    done = subprocess.run(
        [str(BIN / "armreflex"), "eval", "--planner", "apf", "--scene", "static",
         "--episodes", "1", "--quiet", "--ray", address], env=wrong,
        capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr[-2000:]
    assert "--ray" in done.stderr and "Traceback" not in done.stderr
