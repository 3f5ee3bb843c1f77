"""Experiments that reproduce published results on the simulated rig."""
