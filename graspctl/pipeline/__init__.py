"""Perception stages and planners."""
