"""commnav-swarm: communication-aware navigation functions for cooperative target tracking.

The paper's models live in :mod:`commnav_swarm.model` (pure), the roles' step functions in
:mod:`commnav_swarm.roles`, the in-process simulator in :mod:`commnav_swarm.sim`.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("commnav-swarm")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"
