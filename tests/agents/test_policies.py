"""Policy files: the shipped policies load with no unpickling and act as the zips they came from.

A stable-baselines3 zip unpickles its ``data`` entry on load (issue 24, finding 1), so one
loads only with ``trusted=True`` / ``--trust-policy``.
"""

from __future__ import annotations

import base64
import json
import os
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

import agents
import sonar_env  # noqa: F401  (registers the envs)
from agents.policies import POLICY_DIR, load_policy, shipped_model
from agents.policy_files import (
    PolicyFileError,
    export_policy,
    load_policy_file,
    space_from_json,
    space_to_json,
)
from agents.sb3.models import load_model
from sonar_env.errors import SonarEnvError

V0, V1 = "sonar_env/SonarMapping-v0", "sonar_env/SonarMapping-v1"
V2 = "sonar_env/SonarMapping-v2"
#: Every shipped policy: (name, task, version) for load_policy, the env it acts in, the zip.
SHIPPED = [
    ("ppo", None, "v1", V0, {}, "ppo_sonar"),
    ("ppo", "cluster", "v1", V1, {"task": "cluster"}, "ppo_cluster"),
    ("ppo_infogain", "cluster", "v1", V1, {"task": "cluster"}, "ppo_infogain_cluster"),
    ("ppo", "multi", "v1", V1, {"task": "multi"}, "ppo_multi"),
    ("ppo", "room", "v1", V1, {"task": "room"}, "ppo_room"),
    ("ppo", "cluster", "v2", V2, {"task": "cluster"}, "ppo_v2_cluster"),
    ("ppo", "multi", "v2", V2, {"task": "multi"}, "ppo_v2_multi"),
    ("ppo", "room", "v2", V2, {"task": "room"}, "ppo_v2_room"),
]


def _observations(env_id: str, kwargs: dict[str, Any], n: int = 24) -> dict[str, np.ndarray]:
    """``n`` observations of real episodes (seeded random moves), stacked as a batch."""
    env = gym.make(env_id, **kwargs)
    rng = np.random.default_rng(7)
    seen: list[dict[str, np.ndarray]] = []
    seed = 0
    obs, _ = env.reset(seed=seed)
    while len(seen) < n:
        seen.append(obs)
        obs, _, term, trunc, _ = env.step(int(rng.integers(1, env.action_space.n)))
        if term or trunc:
            seed += 1
            obs, _ = env.reset(seed=seed)
    env.close()
    return {k: np.stack([o[k] for o in seen]) for k in seen[0]}


def _logits(policy: Any, batch: dict[str, np.ndarray]) -> torch.Tensor:
    obs, _ = policy.obs_to_tensor(batch)
    with torch.no_grad():
        return policy.get_distribution(obs).distribution.logits


@pytest.mark.parametrize(("name", "task", "version", "env_id", "kwargs", "stem"), SHIPPED)
def test_shipped_policy_acts_as_its_zip(
    name: str, task: str | None, version: str, env_id: str, kwargs: dict[str, Any], stem: str
) -> None:
    zip_path = POLICY_DIR / f"{stem}.zip"
    assert zip_path.exists(), "the zip each policy was converted from stays in the repository"
    assert shipped_model(name, task, version) == POLICY_DIR / f"{stem}.policy.json"
    safe = load_policy(name, task=task, version=version)
    reference = load_model(zip_path).policy
    assert type(safe) is type(reference)
    assert safe.observation_space == reference.observation_space
    batch = _observations(env_id, kwargs)
    a_safe, _ = safe.predict(batch, deterministic=True)
    a_ref, _ = reference.predict(batch, deterministic=True)
    np.testing.assert_array_equal(a_safe, a_ref)
    # Bit-equal logits, not only the same argmax: the same weights in the same network.
    assert torch.equal(_logits(safe, batch), _logits(reference, batch))
    assert len(set(a_ref.tolist())) > 1, "a batch where the policy does more than one thing"


def test_shipped_configs_name_weights_that_exist_and_no_zip() -> None:
    for path in POLICY_DIR.glob("*.policy.json"):
        cfg = json.loads(path.read_text())
        assert (POLICY_DIR / cfg["weights"]).exists()
        assert "zip" not in json.dumps(cfg)


def _evil_zip(tmp_path: Path) -> tuple[Path, Path]:
    """A copy of a shipped zip whose pickled policy class runs ``touch MARKER`` on load."""
    import cloudpickle

    marker = tmp_path / "PWNED"

    class Evil:
        def __reduce__(self) -> tuple[Any, tuple[str]]:
            return (os.system, (f"touch {marker}",))

    with zipfile.ZipFile(POLICY_DIR / "ppo_sonar.zip") as z:
        items = {n: z.read(n) for n in z.namelist()}
    data = json.loads(items["data"])
    data["policy_class"][":serialized:"] = base64.b64encode(cloudpickle.dumps(Evil())).decode()
    items["data"] = json.dumps(data).encode()
    evil = tmp_path / "evil.zip"
    with zipfile.ZipFile(evil, "w") as z:
        for n, b in items.items():
            z.writestr(n, b)
    return evil, marker


def test_untrusted_zip_is_refused_without_running_it(tmp_path: Path) -> None:
    evil, marker = _evil_zip(tmp_path)
    with pytest.raises(PolicyFileError, match="trust-policy") as err:
        agents.load_policy(str(evil))
    assert isinstance(err.value, SonarEnvError) and isinstance(err.value, ValueError)
    assert "unpickles" in str(err.value)
    assert not marker.exists()
    # The v0 evaluation's loader refuses it too.
    from agents.v0.evaluate import make_policy

    with pytest.raises(PolicyFileError):
        make_policy(str(evil))
    assert not marker.exists()


def test_trusted_zip_loads(tmp_path: Path) -> None:
    model = load_policy(POLICY_DIR / "ppo_sonar.zip", trusted=True)
    assert hasattr(model, "policy")  # an SB3 model, as before


def test_cli_refuses_a_zip_without_the_flag(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from sonar_env.cli import main

    evil, marker = _evil_zip(tmp_path)
    for argv in (
        ["evaluate", "--policy", str(evil), "--episodes", "1"],
        ["evaluate", "--env", "v1", "--policy", str(evil), "--episodes", "1"],
        ["benchmark", "--policies", str(evil), "--episodes", "1", "--json", str(tmp_path / "b")],
        ["compare", "--policies", str(evil), "--episodes", "1", "--out", str(tmp_path / "c")],
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--trust-policy" in err, argv
    assert not marker.exists()


def test_export_round_trip_and_tampering(tmp_path: Path) -> None:
    out = export_policy(POLICY_DIR / "ppo_sonar.zip", tmp_path / "p")
    assert out == tmp_path / "p.policy.json"
    assert (tmp_path / "p.safetensors").stat().st_mode & 0o044, "the user's umask, not 0600"
    policy = load_policy_file(out)
    ref = load_policy("ppo")
    for k, v in ref.state_dict().items():
        assert torch.equal(policy.state_dict()[k], v)
    # A weights file that is not the one the config names.
    blob = bytearray((tmp_path / "p.safetensors").read_bytes())
    blob[-5] ^= 1
    (tmp_path / "p.safetensors").write_bytes(bytes(blob))
    with pytest.raises(PolicyFileError, match="SHA-256"):
        load_policy_file(out)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"policy_class": "os.system"}, "policy"),
        ({"features_extractor_class": "builtins.eval"}, "extractor"),
        ({"format": "pickle"}, "not a sonar-env policy"),
        ({"weights": "../ppo_sonar.safetensors"}, "beside it"),
        ({"action_space": {"type": "Discrete", "n": True, "start": 0}}, "Discrete"),
        ({"action_space": {"type": "Discrete", "n": 11, "start": 0}}, "do not fit"),
    ],
)
def test_malformed_config_is_refused(tmp_path: Path, change: dict[str, Any], match: str) -> None:
    src = POLICY_DIR / "ppo_sonar.policy.json"
    cfg = json.loads(src.read_text()) | change
    (tmp_path / "ppo_sonar.safetensors").write_bytes(
        (POLICY_DIR / "ppo_sonar.safetensors").read_bytes()
    )
    bad = tmp_path / "ppo_sonar.policy.json"
    bad.write_text(json.dumps(cfg))
    with pytest.raises(PolicyFileError, match=match):
        load_policy_file(bad)


def test_space_json_round_trip_keeps_dict_order() -> None:
    space = gym.spaces.Dict(
        [
            ("b", gym.spaces.Box(0, 255, (1, 3, 3), np.uint8)),
            (
                "a",
                gym.spaces.Box(np.float32([-1.0, 0.5]), np.float32([1.0, 2.5]), dtype=np.float32),
            ),
        ]
    )
    back = space_from_json(json.loads(json.dumps(space_to_json(space))), Path("x"))
    assert back == space
    assert isinstance(back, gym.spaces.Dict) and list(back.spaces) == ["b", "a"]


def test_a_version_without_its_own_policy_plays_v1s() -> None:
    """v2 ships its own ppo per task; v1 always, and v2 where it has none, play v1's files."""
    for task in ("cluster", "multi", "room"):
        assert shipped_model("ppo", task, "v2").name == f"ppo_v2_{task}.policy.json"
        assert shipped_model("ppo", task).name == f"ppo_{task}.policy.json"
    ig = {t: shipped_model("ppo_infogain", t, "v2").name for t in ("cluster", "multi", "room")}
    # A task without an infogain policy of its own plays the cluster one, of its version
    # where there is one (as ppo's multi and room files are v1's cluster policy).
    assert len(set(ig.values())) == 1
    assert ig["room"] in ("ppo_infogain_v2_cluster.policy.json", "ppo_infogain_cluster.policy.json")
    assert shipped_model("ppo_infogain", "room").name == "ppo_infogain_cluster.policy.json"
