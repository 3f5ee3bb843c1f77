"""The sonar inside other simulators and robotics stacks.

``sonar_env.integrations.mujoco`` (the ``.[mujoco]`` extra) makes the bar a MuJoCo sensor;
``sonar_env.integrations.mcap`` (the ``.[mcap]`` extra) logs a run for Foxglove. Nothing is
imported here, so that neither optional dependency is needed to import the package.
"""
