"""C-Uniform trajectory sampling and the CU-MPPI family of MPPI controllers, from Python.

The work happens in the Rust library ``cuniform`` (module :mod:`cuniform._core`); this package
re-exports it. Errors raised by the library arrive as :class:`ValueError` with the library's
message; array inputs of the wrong dtype are :class:`TypeError`.

Quick start::

    import numpy as np, cuniform
    car = cuniform.Vehicle.builtin("ks")
    bank = cuniform.Bank.uniform(car, 5000)
    ctl = cuniform.Controller("cu_mppi", vehicle=car, bank=bank)
    ctl.set_obstacles(np.array([[2.0, 0.2, 0.4]]), origin=(-2, -4), size=(10, 8))
    ctl.set_goal((5.0, 0.0, 0.0))
    u = ctl.command(np.zeros(3))          # [steering] (rad)
"""

from ._core import (
    Bank,
    Controller,
    Costmap,
    Vehicle,
    __version__,
    bench,
    controller_kinds,
    prepare,
    simulate,
)

__all__ = [
    "Bank",
    "Controller",
    "Costmap",
    "Vehicle",
    "__version__",
    "bench",
    "controller_kinds",
    "prepare",
    "simulate",
]
