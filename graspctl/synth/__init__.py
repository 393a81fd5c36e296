"""Labelled synthetic scene generation."""
