"""ReplayBackend: a recording served again, in order or by nearest pose; record -> replay."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import sonar_env
from agents.policies import load_policy
from sonar_env.backends import ReplayBackend, ReplayMismatch
from sonar_env.backends.recording import RecordingBackend, RecordingWriter
from sonar_env.backends.simulated import SimulatedBackend
from sonar_env.board import BoardBackend
from sonar_env.board.emulator import BoardEmulator, EmulatedBoard
from sonar_env.cli.record import make_env
from sonar_env.envs.replay import replay_env_kwargs
from sonar_env.geometry import Pose
from sonar_env.motion import PositionedBackend, SimulatedMotion
from sonar_env.scene import Scene

SCENE = Scene([(0.6, 0.5), (0.68, 0.5), (0.57, 0.57)])
START = Pose(0.05, 0.5, 0.0)


def _writer(path, meta=None):
    return RecordingWriter(
        path, n_tx=4, n_rx=4, n_samples=1024, sample_rate=200e3, scene=SCENE, meta=meta or {}
    )


def _episode(env, seed, options):
    policy = load_policy("heuristic", task="cluster")
    obs, _ = env.reset(seed=seed, options=options)
    seen, done, first = [obs], False, True
    while not done:
        action, _ = policy.predict(obs, episode_start=np.array([first]), deterministic=True)
        first = False
        obs, _, terminated, truncated, _ = env.step(int(np.asarray(action).item()))
        seen.append(obs)
        done = terminated or truncated
    return seen


def _assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.keys() == y.keys()
        for k in x:
            np.testing.assert_array_equal(x[k], y[k])


def test_record_then_replay_gives_identical_observations(tmp_path):
    path = tmp_path / "run.h5"
    live = RecordingBackend(SimulatedBackend(SCENE), _writer(path))
    recorded = [_episode(make_env(live), s, {"pose": START}) for s in (3, 4)]
    live.close()
    replay = ReplayBackend(path)
    # One capture per observation, but the last (STOP acquires nothing).
    assert len(replay) == sum(len(e) - 1 for e in recorded)
    env = make_env(replay)
    for seed, want in zip((3, 4), recorded, strict=True):
        _assert_same(_episode(env, seed, {"pose": START}), want)
    with pytest.raises(ReplayMismatch, match="used up"):
        env.reset(seed=5, options={"pose": START})
    # Another start pose is not what was recorded.
    replay.rewind()
    with pytest.raises(ReplayMismatch, match="not at the pose asked for"):
        make_env(replay).reset(seed=3, options={"pose": Pose(0.1, 0.5, 0.0)})


def test_emulator_recording_replays_bit_for_bit(tmp_path):
    """Real pyserial over a pty: the board env live, then the same episode from the file."""
    path = tmp_path / "board.h5"
    options = {"pose": Pose()}
    with BoardEmulator(EmulatedBoard(seed=8)) as emu, BoardBackend(emu.port) as board:
        backend = RecordingBackend(
            PositionedBackend(board, SimulatedMotion()),
            _writer(path, {"start_pose": [0.0, 0.0, 0.0]}),
        )
        live = _episode(make_env(backend), 11, options)
        backend.writer.close()
    kwargs, reset_options = replay_env_kwargs(path)
    assert reset_options == options and kwargs["reward"] == "infogain"
    replayed = gym.make(sonar_env.ENV_ID_V1, task="cluster", **kwargs)
    _assert_same(_episode(replayed, 11, reset_options), live)
    rec = kwargs["backend"].recording
    assert rec[0].meta["emulator"] is True and rec[0].temperature_c == 20.0


def test_nearest_pose_within_tolerance_or_raise(tmp_path):
    path = tmp_path / "grid.h5"
    sim = SimulatedBackend(SCENE)
    grid = [Pose(x, y, h) for x in (0.0, 0.05) for y in (0.45, 0.5) for h in (0.0, 0.3)]
    backend = RecordingBackend(sim, _writer(path))
    for p in grid:
        backend.acquire(p)
    backend.close()
    rb = ReplayBackend(path, mode="nearest", tolerance_m=0.01, tolerance_rad=math.radians(3))
    assert len(rb) == 8
    got = rb.acquire(Pose(0.052, 0.497, 0.31))
    assert got.pose == Pose(0.05, 0.5, 0.3)
    np.testing.assert_array_equal(got.echoes, sim.acquire(Pose(0.05, 0.5, 0.3)).echoes)
    # Same answer every time: nothing random, nothing consumed.
    np.testing.assert_array_equal(rb.acquire(Pose(0.05, 0.5, 0.3)).echoes, got.echoes)
    with pytest.raises(ReplayMismatch, match="nearest is record"):
        rb.acquire(Pose(0.2, 0.5, 0.0))
    with pytest.raises(ReplayMismatch, match="within"):
        rb.acquire(Pose(0.05, 0.5, 0.5))
    with pytest.raises(ValueError, match="mode"):
        ReplayBackend(path, mode="random")  # type: ignore[arg-type]


def test_replay_keeps_the_callers_generator_in_step(tmp_path):
    path = tmp_path / "one.h5"
    backend = RecordingBackend(SimulatedBackend(SCENE), _writer(path))
    live_rng = np.random.default_rng(9)
    backend.acquire(START, live_rng)
    backend.close()
    replay_rng = np.random.default_rng(9)
    ReplayBackend(path).acquire(START, replay_rng)
    assert live_rng.integers(1 << 30) == replay_rng.integers(1 << 30)


def test_nearest_mode_refuses_records_of_unknown_pose(tmp_path):
    from sonar_env.backends.base import Acquisition
    from sonar_env.backends.recording import RecordingError

    path = tmp_path / "posed_and_not.h5"
    sim = SimulatedBackend(SCENE)
    writer = _writer(path)
    writer.append(sim.acquire(Pose(0.05, 0.5, 0.0)), commanded=Pose(0.05, 0.5, 0.0))
    unknown = sim.acquire(Pose(0.3, 0.3, 0.0))
    writer.append(Acquisition(unknown.echoes, unknown.sample_rate, pose=None), commanded=None)
    writer.close()
    with pytest.raises(RecordingError, match=r"1 of 2 records have no pose .*record 1"):
        ReplayBackend(path, mode="nearest")
    # Sequentially it never stands in for a pose either (it used to be taken as (0, 0, 0)).
    rb = ReplayBackend(path)
    rb.acquire(Pose(0.05, 0.5, 0.0))
    with pytest.raises(ReplayMismatch):
        rb.acquire(Pose())
