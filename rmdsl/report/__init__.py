"""Reports over run directories: learning curves, IQM with bootstrap intervals, figures and tables.

``rmc report DIR`` (:func:`rmdsl.report.build.build_report`) finds every run
directory under ``DIR`` (:mod:`rmdsl.report.runs`), groups the runs by task
and method label from their stored configurations, aggregates their logs the
way the reference data was made (:mod:`rmdsl.report.curves`), computes the
interquartile mean with its stratified-bootstrap interval
(:mod:`rmdsl.report.stats`), and writes figures (:mod:`rmdsl.report.figures`,
needs matplotlib: the ``report`` extra) and tables
(:mod:`rmdsl.report.summary`). Reading needs neither torch nor matplotlib.
"""
