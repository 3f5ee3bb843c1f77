"""The task families of the envs: what world an episode is drawn from, per version and split.

* :mod:`sonar_env.tasks.config`: the configuration dataclasses and the task tables.
* :mod:`sonar_env.tasks.layouts`: drawing a layout (poles, walls, boxes, start pose).
"""

from sonar_env.tasks.config import (
    DEG,
    TASKS,
    V1_ROI,
    LayoutConfig,
    Randomization,
    TaskConfig,
    get_task,
)

__all__ = ["DEG", "TASKS", "V1_ROI", "LayoutConfig", "Randomization", "TaskConfig", "get_task"]
