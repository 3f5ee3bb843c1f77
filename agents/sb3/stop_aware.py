"""A STOP-aware training signal: running out the clock is made worse than saying STOP.

Why PPO spins (issue 23: 13 of 60 cluster/test episodes truncated, 9 of them ending on
TURN_RIGHT x5-10). v1's rewards are potential-based: the unresolved poles are charged
whatever ends the episode, so the *env's* return of "spin until the limit" is that of
"STOP now" less a few step costs (0.025 a turn). But SB3 treats the step limit as a cut-off:
it bootstraps the truncated step with ``gamma * V(terminal_observation)``, while STOP ends
with nothing more. In a state where the critic still expects something (V > 0), the learner
sees running out the clock as *better* than STOP by V. The policy cannot see the clock, and
the benchmark scores the map where the limit leaves it, so the limit is part of the task:
Pardo et al., *Time Limits in Reinforcement Learning* (ICML 2018), bootstrap at a limit
only when it is not part of the task.

:class:`StopAwareVecEnv` wraps the training VecEnv and changes what the learner sees, never
the env (v1's episodes and rewards stay bit for bit; evaluation and the benchmark run the
plain env):

* ``limit_is_terminal``: the step limit ends the episode for the learner, as STOP does
  (``TimeLimit.truncated`` becomes False: no bootstrap);
* ``truncation_penalty``: charged on the step the limit ends an episode, so that STOP
  beats running out the clock by that much, whatever the critic expects.

In `sonar-env train` it is the config's ``[stop_aware]`` table (``agents/configs/
ppo_v1_stop_aware.toml``); without the table nothing is wrapped.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn


@dataclass(frozen=True)
class StopAwareConfig:
    """How the step limit is charged to the learner.

    Attributes:
        truncation_penalty: Reward subtracted on the step the limit ends an episode (the
            env's own reward otherwise). 1.0 is half an unresolved pole of the shadow reward.
        limit_is_terminal: Whether the learner treats the limit as the episode's end (no
            bootstrap of the last step), as it treats STOP.
    """

    truncation_penalty: float = 1.0
    limit_is_terminal: bool = True

    def __post_init__(self) -> None:
        if not self.truncation_penalty >= 0:
            raise ValueError(
                "StopAwareConfig.truncation_penalty is a magnitude and must be >= 0, got "
                f"{self.truncation_penalty}"
            )

    @classmethod
    def from_table(cls, table: dict[str, Any]) -> StopAwareConfig:
        """The config of a TOML ``[stop_aware]`` table.

        Raises:
            ValueError: On a key the config does not have.
        """
        unknown = set(table) - {"truncation_penalty", "limit_is_terminal"}
        if unknown:
            raise ValueError(
                f"[stop_aware] keys are truncation_penalty and limit_is_terminal; unknown: "
                f"{sorted(unknown)}"
            )
        return cls(
            float(table.get("truncation_penalty", cls.truncation_penalty)),
            bool(table.get("limit_is_terminal", cls.limit_is_terminal)),
        )


class StopAwareVecEnv(VecEnvWrapper):
    """A VecEnv whose learner is charged for episodes the step limit ends (not STOP).

    Args:
        venv: The training VecEnv (its infos carry SB3's ``TimeLimit.truncated``, as
            :func:`agents.make_vec_env`'s and ``DummyVecEnv``'s do).
        config: The penalty and whether the limit is terminal.
    """

    def __init__(self, venv: VecEnv, config: StopAwareConfig | None = None) -> None:
        super().__init__(venv)
        self.config = config or StopAwareConfig()

    def reset(self) -> VecEnvObs:
        """Reset the wrapped VecEnv."""
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        """Step; charge the episodes the limit ended, and mark them terminal if asked."""
        obs, rewards, dones, infos = self.venv.step_wait()
        cut = np.array([bool(info.get("TimeLimit.truncated", False)) for info in infos])
        cut &= np.asarray(dones, dtype=bool)
        if cut.any():
            rewards = np.asarray(rewards, dtype=np.float32).copy()
            rewards[cut] -= np.float32(self.config.truncation_penalty)
            if self.config.limit_is_terminal:
                for i in np.flatnonzero(cut).tolist():
                    # SB3 bootstraps a done step only where this is True.
                    infos[i] = {**infos[i], "TimeLimit.truncated": False, "stop_aware_cut": True}
        return obs, rewards, dones, infos
