"""The task: scenario files validated into a :class:`~coop_marl.task.scenario.Scenario`, the
communication graph, the layout, formation and reference trajectory, and scheduled events."""
