"""symascent.cli."""
