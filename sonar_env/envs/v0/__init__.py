"""SonarMapping-v0, frozen: its env, batched form and renderer, kept for published numbers."""
