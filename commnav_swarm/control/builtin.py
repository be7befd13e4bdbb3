"""The built-in controllers by name: what a scenario's ``controller`` may name without any plugin.

Below both :mod:`commnav_swarm.plugins`, which lists them first among the names of ``commnav plugins``, and
:mod:`.registry`, which loads a controller (a built-in, a registered name or ``module:attr``) through the plugins:
with the table here neither of the two imports the other back. Adding a built-in controller is its module in
``control/`` and one line here.
"""

from __future__ import annotations

from collections.abc import Callable

from commnav_swarm.control.observation import Controller


def builtins() -> dict[str, Callable[[], Controller]]:
    """Name → factory of the built-in controllers (imported on call: loading a scenario that names a plugin, or
    listing the names, loads no controller)."""
    from commnav_swarm.control.cbf import CbfConnectivity
    from commnav_swarm.control.navigation_functions import NoCommNavigationFunction, PaperNavigationFunction

    return {
        "paper-nf": PaperNavigationFunction,
        "nf-no-comm": NoCommNavigationFunction,
        "cbf-connectivity": CbfConnectivity,
    }
