"""rocksph_jax.studies: parametric studies (a base case, a sweep over case keys, a summary).

`spec` reads and resolves a study file into points, `run` runs them (batched by compile
layout), `summary` makes the summary rows, table and figures (`figures`), `cluster` submits
them as cluster jobs, `cli` is `rocksph study`. The names below are the public API.
"""

from rocksph_jax.studies.figures import plot_curves, plot_damage_maps, plot_trend
from rocksph_jax.studies.run import plan, run_study
from rocksph_jax.studies.spec import (
    SUMMARY_COLUMNS,
    Point,
    Study,
    load_study,
    study_from_dict,
    study_to_toml,
)
from rocksph_jax.studies.summary import StudyResult, collect, summarise, summary_markdown

__all__ = [
    "Point", "Study", "StudyResult", "SUMMARY_COLUMNS", "load_study", "study_from_dict",
    "study_to_toml", "plan", "run_study", "collect", "summarise", "summary_markdown",
    "plot_curves", "plot_trend", "plot_damage_maps",
]
