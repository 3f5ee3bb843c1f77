"""The task families of the envs: what world an episode is drawn from, per version and split.

* :mod:`sonar_env.tasks.config`: the configuration dataclasses and the task tables, one per
  version (``TASK_TABLES``: v1's ``TASKS``, v2's ``TASKS_V2``).
* :mod:`sonar_env.tasks.layouts`: drawing a layout (poles, walls, boxes, start pose).
"""

from sonar_env.tasks.config import (
    CLEARANCE,
    DEG,
    EDGE_MARGIN,
    ODOMETRY_HARD,
    TASK_TABLES,
    TASKS,
    TASKS_V2,
    V1_ROI,
    V2_TEST_RANDOMIZATION,
    LayoutConfig,
    Randomization,
    TaskConfig,
    get_task,
)

__all__ = [
    "CLEARANCE",
    "DEG",
    "EDGE_MARGIN",
    "ODOMETRY_HARD",
    "TASKS",
    "TASKS_V2",
    "TASK_TABLES",
    "V1_ROI",
    "V2_TEST_RANDOMIZATION",
    "LayoutConfig",
    "Randomization",
    "TaskConfig",
    "get_task",
]
