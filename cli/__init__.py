"""The ``commnav`` command line (Typer). Installed as ``commnav_cli``; each command is a thin call into the library."""
