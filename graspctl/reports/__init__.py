"""Evaluation against ground truth, report tables and regression gating."""
