"""md-bench: Mind Dreamer and its baselines on one RSSM backbone, with the paper's analysis."""

__all__ = ["__version__"]

__version__ = "0.1.0"
