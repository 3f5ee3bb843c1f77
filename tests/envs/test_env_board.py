"""SonarMapping-v1 on the board: the emulator over a real pty, through real pyserial."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import sonar_env
from sonar_env import Medium, Pose, Rig, Scene
from sonar_env.board import BoardBackend
from sonar_env.board.emulator import BoardEmulator, EmulatedBoard
from sonar_env.robot import Command
from sonar_env.sensing.model import simulated_background

# In the board's frame: the bar starts at its origin, facing +x.
SCENE = Scene([(0.60, 0.00), (0.72, 0.00), (0.57, 0.13)])
START = Pose(0.0, 0.0, 0.0)


def test_v1_on_the_emulator_equals_the_simulator() -> None:
    rig = Rig.paper()
    emu = BoardEmulator(EmulatedBoard(board_id=7, seed=None, scene=SCENE, rig=rig))
    emu.start()
    try:
        with BoardBackend(emu.port) as bb:
            board_env = gym.make(
                sonar_env.ENV_ID_V1,
                backend=bb,
                reward="infogain",
                randomize=False,
                background=simulated_background(rig, Medium()),
            )
            world = board_env.unwrapped.world  # type: ignore[attr-defined]
            assert world.origin == (-0.3, -1.0)
            sim_env = gym.make(sonar_env.ENV_ID_V1, reward="infogain", randomize=False, world=world)
            assert board_env.spec is not None and board_env.spec.nondeterministic
            assert sim_env.spec is not None and not sim_env.spec.nondeterministic
            obs_b, info_b = board_env.reset(seed=3, options={"pose": START})
            obs_s, _ = sim_env.reset(seed=3, options={"scene": SCENE, "pose": START})
            assert set(info_b) == {"moves", "path_length", "blocked", "pose", "blobs"}
            for action in (None, Command.ORBIT_LEFT_MID, Command.TURN_RIGHT, Command.FORWARD):
                if action is not None:
                    obs_b, rb, *_ = board_env.step(action)
                    obs_s, rs, *_ = sim_env.step(action)
                    assert rb == rs
                for key in obs_s:
                    assert np.array_equal(obs_b[key], obs_s[key]), key
            assert emu.board.pose == sim_env.unwrapped.true_pose  # type: ignore[attr-defined]
    finally:
        emu.stop()
