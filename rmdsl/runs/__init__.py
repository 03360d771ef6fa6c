"""The run layer: what a training run is and where it lives, with no torch, Gymnasium, JAX or Ray.

* :mod:`rmdsl.runs.config`: the training configuration, every key's rule,
  validation and coercion;
* :mod:`rmdsl.runs.names`: method and task labels of runs (``sbx-sac-crm``,
  ``half_cheetah_task1``);
* :mod:`rmdsl.runs.presets`: the shipped recipes;
* :mod:`rmdsl.runs.run_dir`: run directories, their logs and checkpoints,
  and how far a run got;
* :mod:`rmdsl.runs.checkpoint_manifest`: checkpoint integrity;
* :mod:`rmdsl.runs.stored`: whether a configuration is the run stored in a
  directory.

Reports (:mod:`rmdsl.report`) and sweeps read runs through this layer; the
learners (:mod:`rmdsl.learners`) write them.
"""
