"""Message buses: the in-memory bus the simulator uses, and Zenoh for real processes."""
