"""``zentrack study``: the reproduction page docs/reproduction.md, from the sweeps' results.

:mod:`.rows` holds a finished sweep (:class:`Sweep`) and its selection and per-cell
aggregation, :mod:`.numbers` computes every number the page states (pure functions of the
sweeps' rows), :mod:`.tables` formats cells and lays out the tables, :mod:`.figures` draws
the figures from the runs' logs, :mod:`.render` fills ``template.md`` (the page's prose),
:mod:`.fair` tunes the laws and writes the fair sweep (``deploy/sweeps/fair.toml``),
:mod:`.comparison` computes the fair comparison's numbers (with :mod:`.stats`), and
:mod:`.cli` is the command (run or read the sweeps and tunes, read the logs, write the page).
"""

from zentrack.deploy.experiments.study.cli import (
    load_sweeps,
    main,
    read_results,
    run_sweeps,
    sweep_file,
    write_report,
)
from zentrack.deploy.experiments.study.figures import shrink_png, write_study_figures
from zentrack.deploy.experiments.study.rows import (
    ADAPTIVE,
    BASE,
    FIX1,
    FL,
    MAIN_CTLS,
    MIT,
    MITK1,
    NOMINAL,
    PAPER,
    STOCHASTIC_FIELDS,
    SWEEPS,
    Sweep,
    settle_time,
)
from zentrack.deploy.experiments.study.tables import MARK, cell_text

__all__ = [
    "ADAPTIVE",
    "BASE",
    "FIX1",
    "FL",
    "MAIN_CTLS",
    "MARK",
    "MIT",
    "MITK1",
    "NOMINAL",
    "PAPER",
    "STOCHASTIC_FIELDS",
    "SWEEPS",
    "Sweep",
    "cell_text",
    "load_sweeps",
    "main",
    "read_results",
    "run_sweeps",
    "settle_time",
    "shrink_png",
    "sweep_file",
    "write_report",
    "write_study_figures",
]
