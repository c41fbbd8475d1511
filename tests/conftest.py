import os

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


class _Recorder:
    """A controller that returns, and keeps, what ``controller`` returns: ``simulate`` clamps
    inputs to the plant's bounds before it records them, so only this shows the controller's
    own output."""

    def __init__(self, controller):
        self.controller = controller
        self.dt = getattr(controller, "dt", None)
        self.outputs = []

    def reset(self, seed=None):
        self.controller.reset(seed)

    def __call__(self, x, t):
        u = np.array(self.controller(x, t), float)
        self.outputs.append(u.copy())
        return u


@pytest.fixture
def recorded():
    """``recorded(controller)``: a wrapper whose ``.outputs`` lists the controller's returns."""
    return _Recorder
