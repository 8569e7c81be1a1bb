"""``sofgan sweep GRID.toml``: grids of trainings, evaluations and engine simulations as Ray tasks, on this
machine or a Ray cluster (docs/sweep.md).

* `grid`: the grid file, expanded into jobs, each with a folder keyed by its full specification;
* `job`: runs one job in its own process (``python -m learned.apps.sweep.job DIR``), resumable;
* `runner`: the Ray side: loopback by default, a thread budget per task, dependencies, progress, failures;
* `table`: the results, mean ± std over seeds, as JSON and Markdown;
* `simulations`: the engine scenarios a simulation grid can run.
"""
