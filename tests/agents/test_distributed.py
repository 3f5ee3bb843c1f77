"""Ray: the local cluster listens on loopback only and needs its token; a small distributed
benchmark equals the local one (CI); two RLlib PPO iterations (slow)."""

from __future__ import annotations

import ipaddress
import os
import subprocess
import sys

import pytest

ray = pytest.importorskip("ray", reason='Ray is optional: pip install -e ".[ray]"')


@pytest.fixture(scope="module")
def local_ray():
    from agents.distributed import connect

    connect("local", num_cpus=2)  # as `benchmark --ray local` and `train --algo rllib-ppo` do
    yield
    ray.shutdown()


def _process_tree(root: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as fh:
                    ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
            except OSError:
                continue
            children.setdefault(ppid, []).append(int(entry))
    tree, todo = set(), [root]
    while todo:
        pid = todo.pop()
        tree.add(pid)
        todo += children.get(pid, [])
    return tree


def _listening_addresses(pids: set[int]) -> list[tuple[str, int, int]]:
    """(address, port, pid) of every listening TCP socket the processes hold (/proc/net)."""
    inodes: dict[str, int] = {}
    for pid in pids:
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                link = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if link.startswith("socket:["):
                inodes[link[8:-1]] = pid
    out = []
    for table, width in (("tcp", 4), ("tcp6", 16)):
        with open(f"/proc/net/{table}") as fh:
            for line in fh.read().splitlines()[1:]:
                f = line.split()
                if f[3] != "0A" or f[9] not in inodes:  # 0A: LISTEN
                    continue
                hex_ip, hex_port = f[1].split(":")
                # /proc prints each 32-bit word of the address in host (little-endian) order.
                raw = b"".join(
                    bytes.fromhex(hex_ip[i : i + 8])[::-1] for i in range(0, 8 * (width // 4), 8)
                )
                out.append((str(ipaddress.ip_address(raw)), int(hex_port, 16), inodes[f[9]]))
    return out


def _loopback(address: str) -> bool:
    ip = ipaddress.ip_address(address)
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_loopback


def test_local_cluster_listens_on_loopback_only(local_ray) -> None:
    found = _listening_addresses(_process_tree(os.getpid()))
    assert len(found) >= 3, f"the GCS, the raylet and a worker listen: {found}"
    exposed = [f for f in found if not _loopback(f[0])]
    assert not exposed, f"listening beyond 127.0.0.1 (0.0.0.0, :: or the host's address): {exposed}"


def test_local_cluster_refuses_a_client_without_its_token(local_ray) -> None:
    gcs = ray.get_runtime_context().gcs_address
    code = f"import ray; ray.init(address={gcs!r}); print(ray.get(ray.remote(lambda: 41).remote()))"
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_AUTH")}
    stranger = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert stranger.returncode != 0 and "41" not in stranger.stdout
    assert "token" in stranger.stderr.lower()


def test_distributed_benchmark_equals_local(local_ray) -> None:
    from agents.benchmark import benchmark

    kw = {"tasks": ["cluster"], "policies": ["static", "heuristic"], "episodes": 3, "seed": 9}
    local = benchmark(**kw)
    remote = benchmark(**kw, ray_address="auto")
    assert remote["results"] == local["results"]
    assert remote["per_episode"] == local["per_episode"]


@pytest.mark.slow
def test_rllib_two_iterations(local_ray, tmp_path) -> None:
    pytest.importorskip("ray.rllib")
    from agents.distributed import train_rllib

    record = train_rllib("cluster", tmp_path, iterations=2, address="auto", train_batch_size=128)
    assert len(record["history"]) == 2
    assert (tmp_path / "run.json").exists()
