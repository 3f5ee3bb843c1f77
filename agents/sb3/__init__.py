"""stable-baselines3 glue: the vector-env adapter, feature extractors and model loading."""
