"""symascent.math."""
