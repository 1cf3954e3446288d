'''Offline analysis of recorded runs: bag -> arrays -> metrics -> figures and report.

Separate stages, each usable (and tested) on its own:

* :mod:`.arrays`: :func:`load_run` reads a run folder or bag into a frozen :class:`RunArrays`;
* :mod:`.metrics`: pure functions on arrays, :func:`compute_metrics` bundles them (:class:`RunMetrics`);
* :mod:`.figures`: the paper-style figures (matplotlib, Agg), PNG and SVG;
* :mod:`.report`: the JSON summary and the Markdown summary beside the figures;
* :mod:`.pipeline`: :func:`~.pipeline.analyze_run` chains them into one output folder.

And :mod:`.sweep`: parameter sweeps on the batch simulator (spec, cases, engines, tables, phase
diagram). The command lines (``formation analyze``, ``figures``, ``sweep``) are
``formation_coordinator.cli``'s.

Nothing here imports rclpy or the workspace's message types: a bag is analysable on its own, and
a sweep runs wherever numpy does. This module imports nothing, so a sweep worker
(``formation_analysis.sweep``) does not load the bag readers: import the stage you use.
'''

