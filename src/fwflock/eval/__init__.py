"""Evaluation layer: rollouts, metrics and figures."""
