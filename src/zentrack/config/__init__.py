"""zentrack.config: the floor below the components — what a run is, as typed data.

``scenario``: the scenario schema and loader (TOML -> :class:`~.scenario.Scenario`, validated
at start, errors naming the field); ``backends``: the registry of robot backends a scenario's
``backend = "<name>"`` names (their options and whether they can step in lockstep);
``bridge_options``: the ROS 2 backend's options.  Components, analysis and deploy import this
floor; it imports only messages, control and physics (the import contracts in pyproject.toml).
"""
