"""Ray: a small distributed benchmark equals the local one (CI); two RLlib PPO iterations (slow)."""

from __future__ import annotations

import pytest

ray = pytest.importorskip("ray", reason='Ray is optional: pip install -e ".[ray]"')


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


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
