"""zentrack.deploy: the top floor — what a user runs.  Its rooms:

- ``cli.py``: the one command table (``zentrack <command>``); the shared flags are
  ``zentrack.options`` (a floor below everything, so components use them too);
- ``launch/``: a run's process graph (``planner``), its supervision (``supervise``), the
  launcher, operator, run files and sites, and ``zentrack launch``;
- ``experiments/``: many runs and their tables — sweep, tune, study, the demo, ``simulate``;
- ``tools/``: commands on one run or log — certify, replay, identify, select, echo/hz/top;
- data: the shipped scenarios (``*.toml``), sweeps (``sweeps/``), tunes (``tunes/``) and the
  Foxglove layout (``foxglove/``), found through :func:`shipped`.
"""

from pathlib import Path

#: the deploy folder (the shipped scenarios and data files live here)
HERE = Path(__file__).resolve().parent


def shipped(*parts: str) -> Path:
    """A shipped data file, e.g. ``shipped("sweeps", "paper.toml")``."""
    return HERE.joinpath(*parts)
