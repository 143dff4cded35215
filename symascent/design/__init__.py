"""symascent.design."""
