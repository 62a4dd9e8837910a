"""Launching a run: the process graph, supervision, the launcher and ``zentrack launch``."""
