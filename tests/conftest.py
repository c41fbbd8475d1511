import os

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

_HIDE = r'''
import sys


class Hide:  # wraps a meta-path finder: it finds no {module}, as on a machine without it
    def __init__(self, finder):
        self.finder = finder

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == {module!r}:
            return None
        return self.finder.find_spec(name, path, target)

    def __getattr__(self, attr):
        return getattr(self.finder, attr)


sys.meta_path[:] = [Hide(f) for f in sys.meta_path]
'''


@pytest.fixture(scope="session")
def without_module():
    """``without_module(name, code)``: ``code`` to run with ``python -c``, preceded by a
    meta-path wrapper under which package ``name`` cannot be imported (as without its extra)."""
    return lambda name, code: _HIDE.format(module=name) + code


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
