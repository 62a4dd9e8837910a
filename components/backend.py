"""The robot backend interface: the plant side of a robot process's realtime loop.

``components/tick_loop.py`` runs the loop (ticker, selection, safety layer, command age, Applied and
Events) over a :class:`Backend`: ``PlantBackend`` (that file) is the simulated robot, the ROS
2 bridge's ``RosRobot`` (``components/bridge.py``) a real one.  A new robot backend is a
subclass of this plus a :class:`BackendKind` — built in, or from another package through the
``zentrack.backends`` entry point group (docs/extending.md).  The registry of kinds is data on the
floor below (``zentrack.config.backends``: a scenario is validated against it without the
components); :class:`BackendKind` and :func:`backends` are named here too because a backend's
author writes both halves from this one module.
"""

from __future__ import annotations

import threading
from typing import Any

from zentrack.config.backends import BackendKind, backends, stepping
from zentrack.control.laws import PoseIn


class Backend:
    """The plant side of the realtime loop: what is measured at a tick and where the decided
    command goes.  :class:`PlantBackend` is the simulated robot; the ROS 2 bridge's backend is
    a real one (components/bridge.py).  The loop, safety layer and selection are the same."""

    def prepare(self, stop: threading.Event, timeout: float) -> str | None:
        """Before the liveliness token (alive = ready): None, or why the robot is not ready."""
        return None

    def measure(self, k: int) -> PoseIn | None:
        """The robot's pose at tick k (None: no pose this tick)."""
        raise NotImplementedError

    def actuate(self, k: int, v: float, w: float) -> None:
        """Apply the command decided for tick k."""

    def dropout(self, k: int) -> None:
        """Tick k had no pose (no decision is made)."""

    def close(self) -> None:
        """At exit, before the final events."""

    def summary(self) -> dict[str, Any]:
        """Extra fields for the summary line."""
        return {}


__all__ = ["Backend", "BackendKind", "backends", "stepping"]
