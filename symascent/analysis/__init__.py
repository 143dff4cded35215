"""symascent.analysis."""
