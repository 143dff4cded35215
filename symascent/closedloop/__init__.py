"""symascent.closedloop."""
