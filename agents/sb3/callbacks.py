"""A training progress bar for stable-baselines3 that needs nothing `make` did not install.

SB3's own ``progress_bar=True`` needs ``tqdm`` and ``rich`` and draws whatever stderr is:
a newcomer's `sonar-env train` died on it after minutes of behaviour cloning (issue 23).
:class:`ProgressBarCallback` draws a plain tqdm bar through :mod:`sonar_env.progress`, which
turns itself off when stderr is not a terminal.

Example::

    from stable_baselines3 import PPO
    from agents.sb3.callbacks import ProgressBarCallback

    model.learn(total_timesteps=20_000, callback=ProgressBarCallback(20_000))
"""

from __future__ import annotations

from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from sonar_env.progress import progress_bar


class ProgressBarCallback(BaseCallback):
    """A bar of env steps on stderr, drawn only on a terminal (and when ``enabled``).

    Args:
        total: The timesteps ``learn`` was asked for (SB3 may run up to a rollout more).
        enabled: The caller's wish (``--no-progress`` turns it off).
        desc: The bar's label.
    """

    def __init__(self, total: int, enabled: bool = True, desc: str = "training") -> None:
        super().__init__()
        self.total = int(total)
        self.enabled = enabled
        self.desc = desc
        self.bar: Any = None

    def _on_training_start(self) -> None:
        self.bar = progress_bar(total=self.total, desc=self.desc, enabled=self.enabled, leave=True)

    def _on_step(self) -> bool:
        # One SB3 step is one step of every sub-env.
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()
