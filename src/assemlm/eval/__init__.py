"""Evaluation: the method registry, metric tables and the ``evaluate`` stage."""
