"""The typed scenario loader, as seen from deploy (scenarios live in deploy/*.toml).

The loader itself is ``zentrack.components.scenario``: components read their scenario with it,
and nothing may import ``deploy`` (it is the top floor), so it lives one floor down.
"""

from zentrack.components.scenario import (  # noqa: F401
    BACKENDS,
    TIMING_MODES,
    ControllerScenario,
    HostScenario,
    RobotScenario,
    Scenario,
    ScenarioError,
    SwitchScenario,
    add_set_flag,
    apply_override,
    controller_params,
    home,
    load_scenario,
    make_params,
    merge_tables,
    parse_param,
    read_toml,
    router_connect,
    scenario_to_dict,
)
from zentrack.components.scenario import __all__ as __all__
