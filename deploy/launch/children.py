"""What a launch starts on a host as :class:`~zentrack.deploy.launch.supervise.Child` objects: the
plan's :class:`~zentrack.deploy.launch.planner.ProcessSpec` list (deploy/launch/planner.py decides what runs;
this module only turns each spec into the mutable child the supervisor starts and watches).

Pure: no process is started and no session opened here (``deploy/launch/launcher.py`` runs them);
a test can build a run's children and read them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from zentrack.config.scenario import RobotScenario, Scenario
from zentrack.deploy.launch.planner import ROBOT_KINDS, ProcessSpec, RunContext, plan, robot_groups
from zentrack.deploy.launch.supervise import Child


def child_of(spec: ProcessSpec) -> Child:
    """The supervised child of one planned process (a fresh one: its state starts empty)."""
    return Child(
        spec.label, spec.kind, list(spec.argv), robot=spec.robots[0] if spec.robots else None,
        restart=spec.restart, start_at=spec.start_at, host=spec.host, remote=spec.remote,
        robots=spec.robots, tokens=spec.tokens, outputs=spec.outputs, inputs=spec.inputs,
        cpus=spec.cpus,
    )  # fmt: skip


def split(children: list[Child]) -> tuple[Child, list[Child], list[Child]]:
    """The children after the router, as the launcher starts them: the logger, the workers
    (view, trajectories, controllers), the robots."""
    rest = [c for c in children if c.kind != "router"]
    (logger,) = [c for c in rest if c.kind == "logger"]
    workers = [c for c in rest if c.kind not in ("logger", *ROBOT_KINDS)]
    return logger, workers, [c for c in rest if c.kind in ROBOT_KINDS]


@dataclass
class Children:
    """The children of one host of a run.  ``host``: this machine's name in the scenario's
    ``[hosts]`` ("" on a one-host run); ``endpoint``: the local router every child is a client
    of; ``plan``: the run's security plan (``--secure``) or None."""

    sc: Scenario
    run_dir: Path
    endpoint: str
    log_level: str = "INFO"
    host: str = ""
    plan: Any = None
    #: ``--view PORT``: the live view's WebSocket port on ``view_host`` (None: no view)
    view: int | None = None
    view_host: str = "127.0.0.1"

    def context(self) -> RunContext:
        return RunContext(self.run_dir, self.endpoint, self.log_level, self.plan, self.view,
                          self.view_host)  # fmt: skip

    def specs(self) -> list[ProcessSpec]:
        return plan(self.sc, self.host, self.context())

    def router_child(self) -> Child:
        return child_of(next(s for s in self.specs() if s.kind == "router"))

    def build(self) -> tuple[Child, list[Child], list[Child]]:
        """The logger, the workers and the robots (the router: :meth:`router_child`)."""
        return split([child_of(s) for s in self.specs()])

    def robot_groups(self) -> list[list[RobotScenario]]:
        return robot_groups(self.sc)
