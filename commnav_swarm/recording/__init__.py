"""The record of one run: recording to MCAP and reading runs back, the per-step view, the Foxglove scene, and the
report of one run (its figures and ``summary.json``, :mod:`.report`) — below the Run value, which writes that
report, and the analysis of many runs."""
