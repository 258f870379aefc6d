"""Evaluation: metrics, vectorised sweeps, reports."""
