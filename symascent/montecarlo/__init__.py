"""symascent.montecarlo."""
