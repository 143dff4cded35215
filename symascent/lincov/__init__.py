"""symascent.lincov."""
