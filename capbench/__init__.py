"""capbench: a benchmark for LLM-written robot code policies on a simulated tabletop."""

__version__ = "0.1.0"
__all__ = ["__version__"]
