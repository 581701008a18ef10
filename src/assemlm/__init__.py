"""AssemLM: the open pipeline behind the AssemLM paper (assets -> AssemBench -> training -> evaluation)."""

__version__ = "0.1.0"
