"""Controllers that misbehave, for the tests: each must stop a run with one clear error naming it."""

import numpy as np


def raises(obs):
    raise RuntimeError("my controller is broken")


def nan(obs):
    return np.full((len(obs.controlled), 2), np.nan)


def wrong_shape(obs):
    return np.zeros(3)


class Still:
    def controls(self, obs):
        return np.zeros((len(obs.controlled), 2))
