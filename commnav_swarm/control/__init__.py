"""Controllers are plugins: anything with ``controls(obs: Observation) -> array (len(obs.controlled), 2)``.

Built-ins: ``paper-nf`` (the paper's navigation functions, Eq. 16–18), ``nf-no-comm`` (the same without the
communication constraint) and ``cbf-connectivity`` (a control-barrier QP). A scenario chooses one with
``controller = …`` and passes it ``[controller_params]``; see :mod:`.registry` for user controllers (and
``ControllerError``) and :mod:`.harness` for what happens to the returned steps.

This package's own namespace holds only what sits below :mod:`commnav_swarm.plugins` (the observation, the
``Controller`` protocol, the built-ins), so that importing any part of it never imports the plugins back.
"""

from commnav_swarm.control.builtin import builtins
from commnav_swarm.control.observation import Controller, Observation

__all__ = ["Controller", "Observation", "builtins"]
