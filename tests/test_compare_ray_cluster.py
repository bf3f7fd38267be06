"""`sb3-mc compare --backend ray --ray-address` on a real two-node Ray cluster: a head and a second node started
with `ray start` as separate processes (as on two machines, here on one), both stopped at the end."""

from __future__ import annotations

import importlib.util
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from node_env_package import MARKS
from test_compare import TESTS, compare, same_rows
from test_compare_reruns import session_processes

from sb3_mc.cli.compare.report import read_rows

NO_RAY = "ray is not installed: pip install 'sb3-mc[ray]'"
pytestmark = [pytest.mark.ray, pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason=NO_RAY)]

RAY = str(Path(sys.executable).with_name("ray"))  # the venv's `ray` command
START_SECONDS = 60.0  # the most a node may take to join
TOKEN_PATH = "RAY_AUTH_TOKEN_PATH"  # the file of the authentication token that Ray reads, when it asks for one


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def start_node(arguments: list[str], environment: dict[str, str]) -> subprocess.Popen:
    """`ray start ... --block` in a session of its own (so that its daemons can be stopped as a group)."""
    return subprocess.Popen(
        [RAY, "start", "--num-cpus=1", "--disable-usage-stats", "--block", *arguments],
        env=environment,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )


def wait_for_port(port: int, head: subprocess.Popen, deadline: float) -> None:
    """Until the head's GCS port takes connections (or the head has died, or the deadline)."""
    while True:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            if head.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the Ray head did not start: {head.stderr.read().decode()}") from None
            time.sleep(0.1)


def stop(nodes: list[subprocess.Popen]) -> None:
    """Kill each node's process group and wait (a few seconds) for its processes to end."""
    for node in nodes:
        if node.poll() is None:
            os.killpg(node.pid, signal.SIGKILL)
        node.wait(10)
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline and any(session_processes(node.pid) for node in nodes):
        time.sleep(0.2)
    for node in nodes:
        for pid in session_processes(node.pid):
            os.kill(pid, signal.SIGKILL)


@pytest.fixture(scope="module")
def cluster() -> Iterator[tuple[str, Path]]:
    """(address, the folder where nodes mark themselves) of a head and a second node, 1 CPU each."""
    folder = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))  # short: Ray's socket paths must fit in 107 bytes
    marks = folder / "marks"
    marks.mkdir()
    # the nodes' workers find the test's gym package on PYTHONPATH, as a cluster's would have it installed
    environment = {**os.environ, MARKS: str(marks), "PYTHONPATH": os.pathsep.join([str(TESTS), *sys.path[1:]])}
    # Ray 2.61 starts a cluster only with an authentication token, the same on every node and on the driver
    # (`ray get-auth-token --generate` makes one in ~/.ray); here a token of the cluster's own, by RAY_AUTH_TOKEN_PATH
    token = folder / "auth_token"
    token.write_text(secrets.token_hex(32))
    environment[TOKEN_PATH] = str(token)
    driver = pytest.MonkeyPatch()
    driver.setenv(TOKEN_PATH, str(token))  # for this process's ray.init, until the cluster stops
    port = free_port()
    address = f"127.0.0.1:{port}"
    nodes: list[subprocess.Popen] = []
    try:
        head = start_node(
            [
                "--head",
                f"--port={port}",
                f"--ray-client-server-port={free_port()}",
                f"--dashboard-agent-listen-port={free_port()}",
                "--include-dashboard=false",
                f"--temp-dir={folder / 'ray'}",
            ],
            environment,
        )
        nodes.append(head)
        deadline = time.monotonic() + START_SECONDS
        wait_for_port(port, head, deadline)
        nodes.append(start_node([f"--address={address}", f"--dashboard-agent-listen-port={free_port()}"], environment))
        import ray

        ray.init(address=address, log_to_driver=False)
        try:
            while sum(node["Alive"] for node in ray.nodes()) < 2:
                assert time.monotonic() < deadline, "the second Ray node did not join"
                time.sleep(0.2)
        finally:
            ray.shutdown()
        yield address, marks
    finally:
        stop(nodes)
        driver.undo()
        shutil.rmtree(folder, ignore_errors=True)


def test_compare_on_a_two_node_cluster_gives_the_local_rows_and_uses_both_nodes(cluster, tmp_path):
    address, marks = cluster
    args = ["--env", "NodeGridWorld4x3-v0", "--gym-packages", "node_env_package", "--algos", "mc", "--seeds", "4"]
    args += ["--timesteps", "2000", "--eval-every", "1000", "--eval-episodes", "5"]
    out = tmp_path / "ray"
    assert compare(out, *args, "--backend", "ray", "--ray-address", address) == 0
    assert len(list(marks.iterdir())) == 2  # each node's workers made the env: the runs ran on both
    rows = read_rows(out / "runs.csv")
    assert sorted({(row["algo"], row["seed"]) for row in rows}) == [("mc", seed) for seed in range(4)]
    local = tmp_path / "local"
    assert compare(local, *args, "--workers", "1") == 0
    assert same_rows(sorted(rows, key=lambda row: row["seed"]), read_rows(local / "runs.csv"))
    summary = (out / "summary.md").read_text()
    assert "backend: ray" in summary and address in summary
