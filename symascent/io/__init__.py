"""symascent.io."""
