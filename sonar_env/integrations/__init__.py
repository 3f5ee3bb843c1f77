"""The sonar inside other simulators and robotics stacks.

``sonar_env.integrations.mujoco`` (the ``.[mujoco]`` extra) makes the bar a MuJoCo sensor;
``sonar_env.integrations.mcap`` (the ``.[mcap]`` extra) logs a run for Foxglove;
``sonar_env.integrations.ros2`` (the ``.[ros2]`` extra) writes ROS 2 messages and bags, and
``replay_path`` runs the bar along a robot's recorded path. Nothing is imported here, so
that no optional dependency is needed to import the package.
"""
