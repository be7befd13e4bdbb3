"""Pure models of the paper: sensing, target motion, channel, workspace, navigation functions, filters, motion.

Nothing in this package performs I/O, reads a clock or imports zenoh, mcap or typer (a test asserts it), so that the
in-process simulator and the Zenoh nodes run exactly the same mathematics.
"""
