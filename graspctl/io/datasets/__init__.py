"""Readers for published dataset layouts found in ../shared/data (each yields the model's types)."""
