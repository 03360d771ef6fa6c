"""``rmc tune``: hyperparameter search over any config keys, with Optuna, on the sweep's workers.

* :mod:`rmdsl.tune.tuning_file` — tuning files (space, objective, budget, trials), validated with line numbers;
* :mod:`rmdsl.tune.space` — the search space: distributions over config keys, checked by the keys' rules;
* :mod:`rmdsl.tune.objective` — ``final``, ``auc`` and ``solved`` from the trials' ``eval.csv``;
* :mod:`rmdsl.tune.optuna_study` — the Optuna study: storage, sampler, pruner, who runs which trial;
* :mod:`rmdsl.tune.search` — :func:`~rmdsl.tune.search.run_tuning`: the driver (ask, train, prune, tell);
* :mod:`rmdsl.tune.status`, :mod:`rmdsl.tune.best`, :mod:`rmdsl.tune.confirm`, :mod:`rmdsl.tune.report` —
  ``--status``, ``--best``, ``--confirm`` and ``--report``;
* :mod:`rmdsl.tune.layout` — where everything lives in the search directory.

Every trial's runs are ordinary ``rmc train`` run directories
(``OUT/trials/<n>/<task>/seed<k>``) made by the sweep's workers. Importing
this package imports neither Optuna nor torch (a tuning file is checked
without them); the driver imports Optuna, the workers torch.
"""

from __future__ import annotations

from rmdsl.tune.tuning_file import Tuning, load_tuning, parse_tuning

__all__ = ["Tuning", "load_tuning", "parse_tuning"]
