"""The frozen SonarMapping-v0 agents: baselines, evaluation, comparison and training."""
