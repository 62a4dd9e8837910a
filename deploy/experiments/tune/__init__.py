"""``zentrack tune TUNE.toml [--trials N] [--seed S] [--workers N | --cluster ADDRESS] [--out DIR]
[--no-figures]``:
search a controller's parameters for an objective stated in the tune file.

A tune file (``deploy/tunes/*.toml``) names the controller (``[controller]``: law, name, the
parameters it keeps), the parameters searched (``[search.<name>]``: ``low``, ``high``,
``log``; ``k`` stands for kx = ky, ``k0`` for kx0 = ky0), and the objective: a set of cells —
plants (``[[plants]]``, the plant tables of scenarios and sweeps, events included) ×
paths (``[[trajectories]]``) × ``seeds`` — each run in process on the pure core for
``duration`` s, scored by its IAE (analysis/metrics.py) plus ``[penalties]``
(``saturation`` × the fraction of ticks where a velocity limit changed the command,
``tv`` × the total variation of the applied v and ω), and aggregated over the cells as their
``mean`` or ``worst``.  ``[defaults]`` is a robot table merged under every cell (start,
safety).

Optuna's TPE sampler, seeded (``seed``, ``--seed``), asks ``batch`` trials at a time; their
cells run as Dask tasks (a local cluster of ``--workers`` processes, or the scheduler at
``--cluster``) and are told back in trial order: the same seed gives the same trials and the
same best, whatever the workers.

Output folder (default ``runs/tune-<name>-<YYYYmmdd-HHMMSS>/``)::

    tuned.toml   the best parameters as a sweep [[controllers]] table (the same name, law
                 and params go under a scenario's [[robots.controllers]])
    tune.json    every trial (its parameters, objective, each cell's IAE, saturation, TV),
                 the best, the objective's definition and the sampler
    tune.png/.svg  the objective over the trials (the best so far) and over each searched
                 parameter (--no-figures: not written)
"""

# The package: ``spec`` (the tune file, typed, and its cells), ``evaluate`` (a cell's score,
# the Dask client, a trial's objective), ``search`` (Optuna's ask/tell loop, the outputs),
# ``cli`` (the command).

from zentrack.deploy.experiments.tune.cli import build_parser, main
from zentrack.deploy.experiments.tune.evaluate import evaluate
from zentrack.deploy.experiments.tune.search import TuneResult, run_tune
from zentrack.deploy.experiments.tune.spec import TuneDef, TuneError, load_tune

__all__ = [
    "TuneDef",
    "TuneError",
    "TuneResult",
    "build_parser",
    "evaluate",
    "load_tune",
    "main",
    "run_tune",
]
