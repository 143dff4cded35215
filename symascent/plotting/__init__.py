"""symascent.plotting."""
