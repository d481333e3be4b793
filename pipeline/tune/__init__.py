"""Auto-tuning of the pipeline's parameters (Optuna, optionally on Ray) and its objectives.

Light on import: `pipeline.tune.space` (imported by the params models for their search-space
annotations) needs pydantic only; Optuna and Ray are imported by the modules that use them.

- `pipeline.tune.space`: ``tune_space(...)`` field annotations and the search space read from
  the params models.
- `pipeline.tune.objective`: ``gt`` and ``labels`` objectives over one session's tracks.
- `pipeline.tune.labels`: the labels CSV (t,id,x,y,label) and its scoring against new tracks.
- `pipeline.tune.executor`: one task interface run in-process or on Ray.
- `pipeline.tune.study`: `run_tuning` (the service-level API) and the Optuna study.
- `pipeline.tune.report`: best params file, report and plot.
- `pipeline.tune.cli`: ``python -m pipeline tune``.
"""
