"""Acquisition backends."""
