"""Recording to MCAP, reading runs back, and the Foxglove scene."""
