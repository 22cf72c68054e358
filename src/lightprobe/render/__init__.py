"""Rendering with environment maps."""
